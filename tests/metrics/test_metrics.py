"""Evaluation metrics on hand-computed cases, and on a real Mixamo character."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from meshret.character import Character
from meshret.metrics import (ContactError, Jitter, JointMSE, LocalJointMSE, PenetrationRatio, WindingTree,
                             contact_error, jitter, joint_mse, joint_positions, kept_contact_share, penetration,
                             penetration_ratio, pose_vertices, rest_pose, split_body, winding_number_exact)
from meshret.registry import METRICS
from meshret.skeleton import PART_INDEX, canonical_skeleton
from tests.conftest import shared_path

HALF = np.array([10.0, 15.0, 5.0])  # torso box half-extents, cm
RADIUS = 4.0  # the "hand" sphere


def _box():
    box = trimesh.creation.box(extents=2 * HALF)
    for _ in range(3):
        box = box.subdivide()  # 768 faces: the winding tree gets several levels
    return box


def _scene(depth: float, open_side: bool = False):
    """A torso box and a sphere 'arm' pushed ``depth`` cm into its +x face: vertices, faces, parts, expected ratio."""
    box = _box()
    faces = box.faces
    if open_side:  # remove the -x side: the box is no longer watertight
        faces = faces[~np.all(np.isclose(box.vertices[faces][..., 0], -HALF[0]), axis=1)]
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=RADIUS)
    centre = np.array([HALF[0] + RADIUS - depth, 0.0, 0.0])
    sv = sphere.vertices + centre
    verts = np.concatenate([box.vertices, sv])
    allf = np.concatenate([faces, sphere.faces + len(box.vertices)])
    parts = np.concatenate([np.full(len(box.vertices), PART_INDEX["torso"]),
                            np.full(len(sv), PART_INDEX["left_arm"])])
    gap = np.abs(np.abs(sv) - HALF).min()
    assert gap > 0.03, "no sphere vertex may sit on the box surface"
    inside = np.all(np.abs(sv) < HALF, axis=1)  # the box's half-extents test, independent of the metric
    return (torch.tensor(verts, dtype=torch.float32), torch.tensor(allf), torch.tensor(parts), inside.mean(),
            torch.tensor(inside))


def _character(verts, faces, parts) -> Character:
    V = verts.shape[0]
    weights = torch.zeros(V, 22)
    weights[:, 0] = 1.0
    offsets = torch.zeros(22, 3)
    return Character("box", verts, faces, canonical_skeleton(offsets), weights, parts, arm_radius=RADIUS)


@pytest.mark.parametrize("depth", [1.3, 3.0])
def test_penetration_sphere_in_box(depth):
    verts, faces, parts, expected, inside = _scene(depth)
    res = penetration(verts, faces, parts, RADIUS, with_depth=True)
    assert 0.1 < expected < 0.5
    assert res.ratio.item() == pytest.approx(expected, abs=1e-6)
    arm = parts == PART_INDEX["left_arm"]
    assert torch.equal(res.mask[0, arm], inside)
    assert not res.mask[0, ~arm].any()  # only arm vertices can be flagged
    d = res.depth[0, arm]
    assert (d[inside] > 0).all() and (d[~inside] <= 0).all()
    assert d.max().item() <= depth + 1.0  # nearest body vertex: the box face grid is 2.5 cm apart


def test_penetration_open_box_same_answer():
    """The -x side removed: winding numbers drift from 0/1 but the +x side's answer is unchanged."""
    verts, faces, parts, expected, _ = _scene(3.0, open_side=True)
    assert not trimesh.Trimesh(verts.numpy(), faces[(parts[faces] == 0).all(1)].numpy()).is_watertight
    res = penetration(verts, faces, parts, RADIUS)
    assert res.ratio.item() == pytest.approx(expected, abs=1e-6)
    w = res.winding[0]
    assert (w[w < 0.5].abs() > 0.02).all() and (1 - w[w > 0.5] > 0.02).all()  # really open: not 0 / 1 ...
    assert (w - 0.5).abs().min() > 0.3  # ... yet far from the threshold


def test_penetration_translated_and_metric():
    verts, faces, parts, expected, _ = _scene(3.0)
    far = verts + torch.tensor([500.0, -300.0, 800.0])  # float32 far from the origin
    assert penetration_ratio(far, faces, parts).item() == pytest.approx(expected, abs=1e-6)
    banded = penetration(verts, faces, parts, RADIUS, band=2.0)  # the sphere is within the band: same answer
    assert banded.ratio.item() == pytest.approx(expected, abs=1e-6)
    ch = _character(verts, faces, parts)
    m = PenetrationRatio()
    m.update(ch, torch.stack([verts, far]))
    out = verts.clone()
    out[parts == PART_INDEX["left_arm"], 0] += 100.0  # the sphere pulled out of the box
    m.update(ch, out[None])
    assert m.compute().item() == pytest.approx(2 * expected / 3, abs=1e-6)
    assert isinstance(METRICS.build("penetration"), PenetrationRatio)


def test_shoulder_cut_is_capped():
    """An 'arm' cut out of a box leaves the body open; the cap closes it, so the arm is outside."""
    box = _box()
    verts = torch.tensor(box.vertices, dtype=torch.float32)
    faces = torch.tensor(box.faces)
    parts = torch.where(verts[:, 0] > HALF[0] - 3.3, PART_INDEX["right_arm"], PART_INDEX["torso"])
    capped = split_body(faces, parts, verts)
    assert capped.num_cap_faces > 0 and len(capped.apex_groups) == 1
    res = penetration(verts, faces, parts, split=capped)
    assert res.ratio.item() == 0.0 and res.winding.max().item() < 0.05
    open_ = penetration(verts, faces, parts, split=split_body(faces, parts, verts, cap=False))
    assert open_.winding.max().item() > 0.15  # the first arm ring sits near the rim of the hole


def test_winding_tree_matches_brute_force():
    torch.manual_seed(0)
    verts, faces, parts, _, _ = _scene(3.0, open_side=True)
    body = faces[(parts[faces] == 0).all(1)]
    pts = torch.randn(400, 3) * torch.tensor([12.0, 17.0, 7.0])
    exact = winding_number_exact(pts, verts, body)
    for leaf in (4, 16, 10_000):
        fast = WindingTree(body, verts, leaf_size=leaf)(verts, pts)
        assert (fast - exact).abs().max() < 0.08
        assert ((fast > 0.5) == (exact > 0.5)).float().mean() > 0.99
    box = _box()
    bv = torch.tensor(box.vertices, dtype=torch.float32)
    inside = (pts.abs() < torch.tensor(HALF, dtype=torch.float32)).all(1)
    w = WindingTree(torch.tensor(box.faces), bv)(bv, pts)
    assert torch.equal(w > 0.5, inside)


def _contact_setup():
    """Sensor 0: hand; 1, 2: body. R_A = 2, R_B = 4. Source: (0,1) at 0.5 R_A, (0,2) at 2.5 R_A (no contact)."""
    T = 3
    src = torch.zeros(T, 3, 3)
    src[:, 1, 0] = 0.5 * 2.0
    src[:, 2, 0] = 2.5 * 2.0
    b = torch.tensor([1.5, 0.25, 0.5])  # target normalised distances of pair (0, 1): apart, closer, equal
    tgt = torch.zeros(T, 3, 3)
    tgt[:, 1, 1] = b * 4.0
    tgt[:, 2, 2] = 0.1  # (0, 2) touches in the output; not a source contact, ignored
    return src, tgt


def test_contact_error_hand_computed():
    src, tgt = _contact_setup()
    err, n = contact_error(src, tgt, [0], [1, 2], None, None, 2.0, 4.0)
    assert n == 3
    assert err.item() == pytest.approx(((0.5 - 1.5) ** 2 + 0 + 0) / 3)
    share, n2 = kept_contact_share(src, tgt, [0], [1, 2], None, None, 2.0, 4.0)
    assert n2 == 3 and share.item() == pytest.approx(2 / 3)
    valid_tgt = torch.tensor([True, False, True])  # sensor 1 missed the target mesh
    err, n = contact_error(src, tgt, [0], [1, 2], None, valid_tgt, 2.0, 4.0)
    assert n == 0 and err.item() == 0.0
    m = METRICS.build("contact_error")
    assert isinstance(m, ContactError)
    m.update(src, tgt, [0], [1, 2], None, None, 2.0, 4.0)
    far = tgt.clone()
    far[:, 1, 1] = 3.0 * 4.0  # all three contacts lost by 2.5 radii
    m.update(src[None], far[None], torch.tensor([0]), torch.tensor([1, 2]), torch.ones(3, dtype=torch.bool), None,
             2.0, 4.0)
    assert m.pairs.item() == 6
    assert m.compute().item() == pytest.approx((1.0 + 3 * 2.5 ** 2) / 6)


def test_joint_mse_and_jitter():
    torch.manual_seed(0)
    T, J, h = 10, 22, 180.0
    gt = torch.randn(T, J, 3) * 30
    off = torch.tensor([1.0, 2.0, 2.0])  # |off|² = 9
    assert joint_mse(gt + off, gt, h).item() == pytest.approx(9 / h)
    assert joint_mse(gt + off, gt, h, local=True).item() == pytest.approx(0.0, abs=1e-9)
    trans = gt + torch.randn(T, 1, 3) * 50  # a pure root translation per frame
    assert joint_mse(trans, gt, h, local=True).item() == pytest.approx(0.0, abs=1e-6)
    m, mlc = METRICS.build("mse"), METRICS.build("mse_lc")
    assert type(m) is JointMSE and isinstance(mlc, LocalJointMSE) and mlc.local
    m.update((gt + off)[None], gt[None], torch.tensor([h]))
    m.update(gt + 2 * off, gt, h)
    assert m.compute().item() == pytest.approx((9 + 36) / 2 / h)

    fps, acc = 30.0, 981.0
    t = torch.arange(31) / fps
    base = torch.randn(J, 3) * 20
    const = base + t[:, None, None] * torch.randn(J, 3) * 100
    assert jitter(const, h, fps).item() == pytest.approx(0.0, abs=1e-2 / h)
    para = base.expand(31, J, 3).clone()
    para[..., 1] += 0.5 * acc * t[:, None] ** 2
    assert jitter(para, h, fps).item() == pytest.approx(acc / h, rel=1e-3)
    jm = METRICS.build({"type": "jitter", "fps": fps})
    assert isinstance(jm, Jitter)
    jm.update(para[None], torch.tensor([h]))
    jm.update(const, h)
    assert jm.compute().item() == pytest.approx(acc / h / 2, rel=1e-3)


def test_posing_rest_and_chunks():
    torch.manual_seed(0)
    verts, faces, parts, _, _ = _scene(3.0)
    ch = _character(verts, faces, parts)
    rot, root = rest_pose(ch, 2)
    assert torch.allclose(pose_vertices(ch, rot, root)[1], verts, atol=1e-4)
    assert torch.allclose(joint_positions(ch, rot, root)[0], ch.rest_joints, atol=1e-5)
    import roma

    R = roma.random_rotmat((5, 22))
    tr = torch.randn(5, 3) * 10
    a = pose_vertices(ch, R, tr, chunk=2)
    b = pose_vertices(ch, R, tr)
    assert torch.allclose(a, b, atol=1e-5)
    assert torch.allclose(b[3] - tr[3], verts @ R[3, 0].T, atol=1e-3)  # all weight on the root


def test_mousey_rest_and_clip():
    """Real data: ~0 at the T-pose (arms away from the body); the Angry clip folds the arms into the belly."""
    import meshret

    ch = meshret.load_character(shared_path("mixamo", "characters", "Mousey.npz"))
    split = split_body(ch.faces, ch.parts, ch.vertices)
    rest = pose_vertices(ch, *rest_pose(ch, 1))
    r = penetration(rest, ch.faces, ch.parts, ch.arm_radius, split=split)
    assert r.ratio.item() < 0.005
    assert r.winding.max().item() < 0.1
    bvh = shared_path("mixamo", "motions", "Mousey", "Angry.bvh")
    try:
        motion = meshret.load_motion(bvh)
    except (ImportError, NotImplementedError) as e:  # the BVH reader may be missing
        pytest.skip(f"BVH reader not available: {e}")
    frames = torch.arange(0, motion.num_frames, 100)
    posed = pose_vertices(ch, motion.matrices()[frames], motion.root[frames])
    ratio = penetration(posed, ch.faces, ch.parts, ch.arm_radius, split=split).ratio
    print(f"Mousey Angry: mean penetration {ratio.mean():.3f} over {len(frames)} frames")
    assert ratio.mean().item() > 0.1
