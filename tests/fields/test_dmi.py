"""DMI and distance-matrix fields: selection against brute force, invariance, config swaps, masks.

Every check on a character runs on a generated body (no data files) and on Mousey (../shared/data).
"""

from __future__ import annotations

import math

import pytest
import roma
import torch

import meshret
from meshret.errors import ConfigError, InvalidValueError
from meshret.fields import DMIField, FieldValue, naive_field
from meshret.registry import FIELDS, SENSOR_LAYOUTS
from meshret.sensors import extract_sensors, pose_sensors
from meshret.skeleton import PART_INDEX
from tests.conftest import SHARED_DATA
from tests.sensors.synthetic import character


@pytest.fixture(scope="module", params=["generated:average", "Mousey"])
def body(request):
    """A character and its paper sensors: a generated body (always runs) and Mousey (needs ../shared/data)."""
    ch = character(request.param)
    return ch, extract_sensors(ch)


def smooth_poses(B, T, seed=0, dtype=torch.float64):
    """Random smooth local rotations (B, T, 22, 3, 3) and root (B, T, 3)."""
    g = torch.Generator().manual_seed(seed)
    t = torch.linspace(0, 1, T, dtype=torch.float64)[None, :, None, None]
    a = torch.randn(B, 1, 22, 3, generator=g, dtype=torch.float64) * 0.5
    w = torch.randn(B, 1, 22, 3, generator=g, dtype=torch.float64) * 3
    rot = roma.rotvec_to_rotmat(a * torch.sin(w * t + a))
    root = torch.tensor([0.0, 35.0, 0.0], dtype=torch.float64) + 10 * torch.sin(3 * t[..., 0] + torch.randn(B, 1, 3,
                                                                                  generator=g, dtype=torch.float64))
    return rot.to(dtype), root.to(dtype)


def posed_of(ch, s, rot, root):
    dt = rot.dtype
    w = s.weights.to(dt)
    w = w / w.sum(-1, keepdim=True).clamp(min=1e-12)  # rows sum to 1 in this precision (rigid motions exact)
    return pose_sensors(s.as_tensor().to(dt), w, rot, root, ch.skeleton.offsets.to(dt), ch.skeleton.parents)


def clip_or_random(ch, T=30):
    """A real clip of the character when the clip exists, else random smooth poses (a clip that
    exists and fails to load fails the test: it is never swapped for random poses)."""
    path = SHARED_DATA / "mixamo" / "motions" / ch.name / "Angry.bvh"
    if not path.exists():
        rot, root = smooth_poses(1, T)
        return rot, root, "random"
    m = meshret.load_motion(path)
    m = m.slice(0, min(m.num_frames, 4 * T))
    rot = m.matrices()[::4][:T][None].double()
    root = m.root[::4][:T][None].double()
    return rot, root, "clip"


def _brute_selection(posed, valid, parts, obs_part, tgt_part, n_near, n_far):
    """Per (b, t, k): the sets of nearest / farthest valid target indices by sorting all distances."""
    obs = torch.nonzero(parts == PART_INDEX[obs_part]).squeeze(1)
    cols = torch.nonzero(parts == PART_INDEX[tgt_part]).squeeze(1)
    cols = cols[valid[0, cols]]
    d = (posed[:, :, obs, None, 0] - posed[:, :, None, cols, 0]).norm(dim=-1)
    order = torch.argsort(d, dim=-1)
    return cols[order[..., :n_near]], cols[order.flip(-1)[..., :n_far]]


# ---------------------------------------------------------------------------------------------------- selection


@pytest.mark.parametrize("L, ratio", [(10, 1.0), (10, 0.0), (10, 0.5), (4, 0.75), (2, 0.5)])
def test_selection_matches_brute_force(body, L, ratio):
    """Few slots per part (L = 4: 3 near and 1 far, as the shipped CPU recipes) take the arg-min path,
    many take topk: both give the brute-force sets in order."""
    ch, s = body
    rot, root = smooth_poses(2, 6, seed=3)
    posed = posed_of(ch, s, rot, root)
    field = DMIField(L=L, proximal_ratio=ratio)
    valid = s.valid[None].expand(2, -1)
    sel = field.select(posed, valid)
    parts = s.part
    for name, g in sel.groups.items():
        start = 0
        for tp in g.target_parts:
            slots = slice(start, start + field.L)
            near, far = _brute_selection(posed, valid, parts, name, tp, field.n_near, field.n_far)
            got = g.targets[..., slots]
            assert torch.equal(got[..., :field.n_near], near)  # ascending distance
            assert torch.equal(got[..., field.n_near:], far)  # descending distance
            assert bool(g.near[slots][:field.n_near].all()) and not bool(g.near[slots][field.n_near:].any())
            start += field.L
        if ratio == 1.0:
            assert g.near.all()
        if ratio == 0.0:
            assert not g.near.any()


@pytest.mark.parametrize("k", [1, 2, 3, 4, 6])
@pytest.mark.parametrize("largest", [False, True])
def test_extreme_indices_equal_topk(k, largest):
    """The arg-min passes that replace topk for few slots return topk's indices in topk's order."""
    from meshret.fields.base import _extreme_indices

    x = torch.randn(3, 5, 7, 40, generator=torch.Generator().manual_seed(k))
    want = x.topk(k, dim=-1, largest=largest, sorted=True).indices
    assert torch.equal(_extreme_indices(x, k, largest), want)
    x[..., :10] = 1e12  # invalid targets pushed to the end (as select's penalty does): still the valid ones
    got = _extreme_indices(x if not largest else -x, k, largest)
    assert torch.equal(got, (x if not largest else -x).topk(k, dim=-1, largest=largest, sorted=True).indices)
    assert (got >= 10).all()


def test_topk_equals_naive_all_pairs(body):
    ch, s = body
    rot, root = smooth_poses(2, 5, seed=4)
    posed = posed_of(ch, s, rot, root)
    field = FIELDS.build({"type": "dmi"})
    valid = s.valid[None].expand(2, -1)
    fast = field(posed, valid, s.coords)
    slow = naive_field(field, posed, valid, s.coords)
    assert list(fast) == list(slow) == ["left_arm", "right_arm", "left_leg", "right_leg"]
    for g in fast:
        assert torch.equal(fast[g].targets, slow[g].targets)
        assert torch.equal(fast[g].validity, slow[g].validity)
        assert torch.allclose(fast[g].values, slow[g].values, atol=1e-10)
    # float32: the same pairs and vectors to float tolerance
    f32 = field(posed.float(), valid, s.coords)
    n32 = naive_field(field, posed.float(), valid, s.coords)
    for g in f32:
        same = (f32[g].targets == n32[g].targets).float().mean()
        assert same > 0.999
        agree = f32[g].targets == n32[g].targets
        assert torch.allclose(f32[g].values[agree], n32[g].values[agree], atol=1e-3)


def test_field_values_layout_and_shapes(body):
    ch, s = body
    rot, root = smooth_poses(1, 3, seed=5)
    posed = posed_of(ch, s, rot, root)
    field = DMIField()
    fv = field(posed, s.valid, s.coords)
    assert isinstance(fv, FieldValue) and fv.columns == ("d_n", "d_t", "d_b", "b_i", "b_j", "l_i", "l_j", "phi_i",
                                                         "phi_j")
    g = fv["left_arm"]
    assert g.values.shape == (1, 3, 48, 60, 9) and g.vectors.shape == (1, 3, 48, 60, 3)
    assert fv["left_leg"].values.shape == (1, 3, 32, 40, 9)
    assert field.group_sizes() == {"left_arm": (48, 60), "right_arm": (48, 60), "left_leg": (32, 40),
                                   "right_leg": (32, 40)}
    ok = g.validity
    # d = frames_i @ (p_j - p_i): check one pair by hand
    b, t, k, m = [int(x[0]) for x in torch.nonzero(ok)[:1].T]
    i, j = int(g.observers[k]), int(g.targets[b, t, k, m])
    d = posed[b, t, i, 1:] @ (posed[b, t, j, 0] - posed[b, t, i, 0])
    assert torch.allclose(g.vectors[b, t, k, m], d)
    expected = torch.stack([s.coords[i, 0], s.coords[j, 0], s.coords[i, 1], s.coords[j, 1], s.coords[i, 2],
                            s.coords[j, 2]]).double()
    assert torch.allclose(g.values[b, t, k, m, 3:], expected, atol=1e-6)
    # semantics of the observer are the same for every slot; invalid slots are zero
    assert g.values[~ok].abs().sum() == 0
    # near slots are closer than far slots
    dist = g.vectors.norm(dim=-1)
    near = g.near
    both = ok[..., :20].all(-1)
    assert (dist[..., :20][..., near[:20]].max(-1).values <= dist[..., :20][..., ~near[:20]].min(-1).values)[both].all()


def test_invalid_sensors_never_selected_and_masks_combine(body):
    ch, s = body
    rot, root = smooth_poses(2, 3, seed=6)
    posed = posed_of(ch, s, rot, root)
    field = DMIField(L=20)
    valid = s.valid[None].repeat(2, 1)
    torso = torch.nonzero((s.part == PART_INDEX["torso"]) & s.valid).squeeze(1)
    valid[1, torso[7:]] = False  # character 1 keeps 7 valid torso sensors: fewer than L
    sel = field.select(posed, valid)
    g = sel.groups["left_arm"]
    tslots = slice(2 * 20, 3 * 20)  # torso is the third target part
    tgt, ok = g.targets[..., tslots], g.valid[..., tslots]
    assert valid[1][tgt[1][ok[1]]].all() and valid[0][g.targets[0][g.valid[0]]].all()
    obs_ok = valid[1, g.observers][None, :]
    assert (ok[1].sum(-1)[:, obs_ok[0]] == 7).all()  # 7 valid slots, no pair twice
    for row_t, row_ok in zip(tgt[1].reshape(-1, 20), ok[1].reshape(-1, 20)):
        assert len(set(row_t[row_ok].tolist())) == int(row_ok.sum())
    # the other character's validity masks pairs out (M_tgt = M_src minus B's invalid sensors)
    other = valid.clone()
    other[:, torch.nonzero(s.part == PART_INDEX["head"]).squeeze(1)] = False
    fv = field.compute(posed, sel, valid, valid_other=other, coords=s.coords)
    assert not fv["left_arm"].validity[..., 20:40].any() and fv["left_arm"].validity[..., :20].any()
    assert (fv["left_arm"].validity <= g.valid).all()


# ---------------------------------------------------------------------------------------------------- invariance


def test_rigid_transform_leaves_the_field_unchanged(body):
    ch, s = body
    rot, root, kind = clip_or_random(ch)
    g = torch.Generator().manual_seed(7)
    R = roma.rotvec_to_rotmat(torch.randn(3, generator=g, dtype=torch.float64) * 2.0)
    t = torch.randn(3, generator=g, dtype=torch.float64) * 100
    rot2 = rot.clone()
    rot2[:, :, 0] = R @ rot[:, :, 0]
    root2 = root @ R.T + t
    field = DMIField()
    a = field(posed_of(ch, s, rot, root), s.valid, s.coords)
    b = field(posed_of(ch, s, rot2, root2), s.valid, s.coords)
    for name in a:
        ok = a[name].validity
        assert torch.equal(ok, b[name].validity)
        # (an invalid observer sits at the origin, which the motion does not move: compare valid slots)
        assert torch.equal(a[name].targets[ok], b[name].targets[ok]), f"{kind}: selection changed"
        assert torch.allclose(a[name].values, b[name].values, atol=1e-8), kind
    # the selection of A applied to the moved body gives the same field (D̂ path)
    sel = field.select(posed_of(ch, s, rot, root), s.valid)
    c = field.compute(posed_of(ch, s, rot2, root2), sel, s.valid, coords=s.coords)
    assert all(torch.allclose(a[n].values, c[n].values, atol=1e-8) for n in a)
    # float32 with the stored float32 weights: the same up to float tolerance (a near-tie may swap a pair)
    f32 = [pose_sensors(s.as_tensor(), s.weights, r.float(), x.float(), ch.skeleton.offsets, ch.skeleton.parents)
           for r, x in ((rot, root), (rot2, root2))]
    a32, b32 = field(f32[0], s.valid, s.coords), field(f32[1], s.valid, s.coords)
    for name in a32:
        same = (a32[name].targets == b32[name].targets) & a32[name].validity & b32[name].validity
        assert same.float().sum() > 0.999 * a32[name].validity.float().sum()
        assert torch.allclose(a32[name].values[same], b32[name].values[same], atol=2e-3)


def test_field_is_differentiable_in_rotations(body):
    ch, s = body
    rot, root = smooth_poses(1, 2, seed=8)
    rot.requires_grad_(True)
    posed = posed_of(ch, s, rot, root)
    field = DMIField(L=8)
    sel = field.select(posed.detach(), s.valid)
    fv = field.compute(posed, sel, s.valid, coords=s.coords)
    sum(g.vectors.sum() for g in fv.groups.values()).backward()
    assert torch.isfinite(rot.grad).all() and rot.grad[:, :, 16].abs().sum() > 0


# ---------------------------------------------------------------------------------------------------- config


def test_config_swaps_layout_and_field(body):
    ch, _ = body
    layout = SENSOR_LAYOUTS.build({"type": "phi_half"})
    s = extract_sensors(ch, layout)
    assert s.num_sensors == 144
    rot, root = smooth_poses(2, 4, seed=9, dtype=torch.float32)
    posed = posed_of(ch, s, rot, root)
    field = FIELDS.build({"type": "distance_matrix", "L": 8}, layout=layout)
    fv = field(posed, s.valid, s.coords, height=torch.full((2,), ch.height))
    g = fv["left_arm"]
    assert g.values.shape == (2, 4, 24, 24, 7) and fv.columns[0] == "dist"
    ok = g.validity
    i = g.observers[None, None, :, None].expand_as(g.targets)
    dist = (posed[:, :, :, 0].gather(2, g.targets.flatten(2)[..., None].expand(-1, -1, -1, 3)).reshape(*g.targets.shape, 3)
            - posed[:, :, :, 0].gather(2, i.flatten(2)[..., None].expand(-1, -1, -1, 3)).reshape(*i.shape, 3)).norm(dim=-1)
    assert torch.allclose(g.values[..., 0][ok], (dist / ch.height)[ok], atol=1e-5)
    lh = SENSOR_LAYOUTS.build("l_half")
    s2 = extract_sensors(ch, lh)
    fv2 = FIELDS.build({"type": "dmi", "L": 6, "proximal_ratio": 1.0}, layout=lh)(posed_of(ch, s2, rot, root), s2.valid)
    assert fv2["right_leg"].values.shape == (2, 4, 16, 12, 9) and fv2["right_leg"].near.all()
    with pytest.raises(InvalidValueError, match="height"):
        field(posed, s.valid, s.coords)
    # the same with a field built without the layout: parts and coords passed as plain tensors
    plain = FIELDS.build({"type": "distance_matrix", "L": 8})
    fv3 = plain(posed, s.valid, s.coords, parts=s.part, height=torch.full((2,), ch.height))
    assert torch.equal(fv3["left_arm"].values, g.values)
    with pytest.raises(InvalidValueError, match="parts="):
        plain(posed, s.valid, s.coords, height=torch.full((2,), ch.height))


def test_config_errors_name_the_near_miss():
    with pytest.raises(ConfigError, match="'dmi'"):
        FIELDS.build({"type": "dmii"})
    with pytest.raises(ConfigError, match="proximal_ratio"):
        FIELDS.build({"type": "dmi", "proximal_ration": 0.5})
    with pytest.raises(ConfigError, match="left_arm"):
        FIELDS.build({"type": "dmi", "groups": {"left_arn": ["torso"]}})
    with pytest.raises(ConfigError, match="proximal_ratio"):
        FIELDS.build({"type": "dmi", "proximal_ratio": 2.0})
    f = FIELDS.build({"type": "dmi", "groups": [["left_leg", ["torso"]]], "L": 4, "clean": True})
    assert list(f.groups) == ["left_leg"] and f.dim == 9


def test_bad_shapes_raise():
    field = DMIField(L=4)
    with pytest.raises(InvalidValueError, match="B, T, S, 4, 3"):
        field.select(torch.zeros(3, 288, 4, 3), torch.ones(288, dtype=torch.bool))
    with pytest.raises(InvalidValueError, match="validity"):
        field.select(torch.zeros(1, 2, 288, 4, 3), torch.ones(100, dtype=torch.bool))
    posed = torch.randn(1, 2, 288, 4, 3)
    fv = field(posed, torch.ones(288, dtype=torch.bool))
    assert math.isfinite(float(fv["left_arm"].values.sum()))
