"""The fast body query (meshret.body_sdf) against the exact winding number and exact distances.

Truth: the penetration metric's winding number on the posed, capped body (inside: ``w > 0.5``) and
libigl's exact point-to-mesh distance to that posed surface, neither of which uses the grid.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import meshret
from meshret.body_sdf import body_sdf
from meshret.kinematics import forward_kinematics, skinning_transforms
from meshret.metrics.penetration import penetration, split_body
from meshret.metrics.posing import pose_vertices
from meshret.skeleton import CANONICAL_PARENTS, JOINT_INDEX
from tests.conftest import shared_path


def _compare(ch, R: torch.Tensor, root: torch.Tensor) -> tuple[float, float, float]:
    """(sign agreement over posed arm vertices, mean |depth error| cm over the inside ones, inside share)."""
    import igl

    posed = pose_vertices(ch, R, root)
    split = split_body(ch.faces, ch.parts, ch.vertices)
    exact = penetration(posed, ch.faces, ch.parts, split=split).winding > 0.5  # (T, A), arm_index order
    g_rot, g_pos = forward_kinematics(R, root, ch.skeleton.offsets, CANONICAL_PARENTS)
    A_R, A_t = skinning_transforms(g_rot, g_pos, ch.rest_joints)
    arm = posed[:, split.arm_index]
    s = body_sdf(ch).query(arm, A_R, A_t)
    errors = []
    faces = split.faces.numpy().astype(np.int64)
    for t in range(arm.shape[0]):
        i = exact[t].nonzero()[:, 0]
        if len(i):
            V = split.extend(posed[t:t + 1])[0].double().numpy()
            d, _, _, _ = igl.signed_distance(arm[t, i].double().numpy(), V, faces)
            errors.append((torch.tensor(np.abs(d), dtype=torch.float32) + s[t, i]).abs())  # depth = -s
    err = torch.cat(errors) if errors else torch.zeros(0)
    return float(((s < 0) == exact).float().mean()), float(err.mean()) if len(err) else 0.0, float(exact.float().mean())


def _arms_into_the_belly(n: int = 12) -> tuple[torch.Tensor, torch.Tensor]:
    """(n, 22, 3, 3) rest-relative rotations: the arms swung down and across the torso, deeper and deeper,
    the spine bent a little; (n, 3) root at the origin."""
    import roma

    R = torch.eye(3).repeat(n, 22, 1, 1)
    for k in range(n):
        a = k / (n - 1)
        for side, sign in (("Left", 1.0), ("Right", -1.0)):
            down = roma.rotvec_to_rotmat(torch.tensor([0.0, 0.0, -sign * math.radians(70.0)]))
            fwd = roma.rotvec_to_rotmat(torch.tensor([0.0, sign * math.radians(40.0 + 50.0 * a), 0.0]))
            R[k, JOINT_INDEX[f"{side}Arm"]] = fwd @ down
            R[k, JOINT_INDEX[f"{side}ForeArm"]] = roma.rotvec_to_rotmat(torch.tensor([0.0, sign * math.radians(60.0 * a), 0.0]))
        R[k, JOINT_INDEX["Spine1"]] = roma.rotvec_to_rotmat(torch.tensor([math.radians(10.0 * a), 0.0, 0.0]))
    return R, torch.zeros(n, 3)


def test_rest_pose_is_the_rest_body():
    """In the rest pose the query is the grid itself: hips and head inside, the T-posed arms outside."""
    from meshret.procedural.bodies import make_character

    ch = make_character("average", seed=0)
    sdf = body_sdf(ch)
    assert sdf.rest_query(ch.rest_joints[[JOINT_INDEX["Spine1"], JOINT_INDEX["Head"]]]).max() < -2.0
    split = split_body(ch.faces, ch.parts, ch.vertices)
    I, z = torch.eye(3).expand(1, 22, 3, 3), torch.zeros(1, 22, 3)
    hands = ch.vertices[ch.weights[:, JOINT_INDEX["LeftHand"]] > 0.9]
    assert (sdf.query(hands[None], I, z) > 1.0).all()
    body = ch.vertices[split.body_index]
    assert sdf.rest_query(body).abs().mean() < 0.3  # on the surface (cm)


def test_fast_query_matches_the_winding_number_on_a_procedural_body():
    from meshret.procedural.bodies import make_character

    ch = make_character("average", seed=0)
    R, root = _arms_into_the_belly()
    agree, depth_err, inside = _compare(ch, R, root)
    assert inside > 0.02, "the poses must put arm vertices inside the body for the test to mean anything"
    assert agree >= 0.99
    assert depth_err < 0.5


@pytest.mark.parametrize("target", ["AJ", "Man"])
def test_fast_query_matches_the_winding_number_on_real_characters(target):
    from meshret.retarget import Retargeter

    chars = shared_path("mixamo", "characters")
    src, tgt = meshret.load_character(chars / "Mousey.npz"), meshret.load_character(chars / f"{target}.npz")
    m = meshret.load_motion(shared_path("mixamo", "motions", "Mousey", "Gangnam Style.bvh")).resample(30)
    copy = Retargeter.copy().retarget(m, src, tgt)
    idx = torch.arange(0, copy.num_frames, 8)
    agree, depth_err, inside = _compare(tgt, copy.matrices()[idx], copy.root[idx])
    assert inside > 0.02
    assert agree >= 0.99
    assert depth_err < 0.5


def test_push_out_moves_the_arm_not_the_body():
    """With the body's transforms detached (as refinement uses it), the gradient of an inside arm point's
    signed distance points out of the body, and no gradient reaches the body's joints."""
    from meshret.procedural.bodies import make_character

    ch = make_character("average", seed=0)
    sdf = body_sdf(ch)
    chest = ch.rest_joints[JOINT_INDEX["Spine1"]]
    p = (chest + torch.tensor([0.0, 0.0, 3.0]))[None, None].clone().requires_grad_(True)  # inside, in front
    A_R = torch.eye(3).expand(1, 22, 3, 3).clone().requires_grad_(True)
    A_t = torch.zeros(1, 22, 3, requires_grad=True)
    s = sdf.query(p, A_R.detach(), A_t.detach())
    assert s.item() < 0
    s.sum().backward()
    assert p.grad[0, 0, 2] > 0.8  # d s / d z: out through the front (+Z)
    assert A_R.grad is None and A_t.grad is None


def test_query_gradient_through_the_winning_piece_equals_the_min_over_all_pieces():
    """The query samples every piece without gradient and then only each point's winning piece with it;
    value and gradient equal the plain min over all pieces (computed here the direct way)."""
    from meshret.body_sdf import PENALTY
    from meshret.procedural.bodies import make_character

    ch = make_character("average", seed=0)
    sdf = body_sdf(ch)
    R, root = _arms_into_the_belly(4)
    g_rot, g_pos = forward_kinematics(R, root, ch.skeleton.offsets, CANONICAL_PARENTS)
    A_R, A_t = skinning_transforms(g_rot, g_pos, ch.rest_joints)
    jitter = torch.randn(4, 1, 3, generator=torch.Generator().manual_seed(0))
    pts = (ch.vertices[::7][None] + jitter).requires_grad_(True)
    fast = sdf.query(pts, A_R, A_t)
    (g_fast,) = torch.autograd.grad(fast.sum(), pts)

    Rj, tj = A_R[:, sdf.joints], A_t[:, sdf.joints]
    local = torch.einsum("tjba,tpb->jtpa", Rj, pts) - torch.einsum("tjba,tjb->jta", Rj, tj)[:, :, None]
    g = sdf._normalised(local)
    J, T, P = len(sdf.joints), *pts.shape[:2]
    s = torch.nn.functional.grid_sample(sdf.sdf, g.reshape(1, 1, 1, -1, 3), align_corners=True,
                                        padding_mode="border").reshape(J, T, P)
    m = torch.nn.functional.grid_sample(sdf.region, g.reshape(J, 1, 1, T * P, 3), align_corners=True,
                                        padding_mode="border").reshape(J, T, P)
    ref = (s + (PENALTY * torch.relu(sdf.threshold - m) / sdf.threshold).detach()).min(0).values
    (g_ref,) = torch.autograd.grad(ref.sum(), pts)
    assert torch.allclose(fast, ref, atol=1e-5)
    assert torch.allclose(g_fast, g_ref, atol=1e-5)
    assert (fast < 0).any() and (fast > 0).any()


def _points_around_an_obese_body(seed: int):
    """(the body's grid, (5, V, 3) points scattered 8 cm around every 5th rest vertex, A_R, A_t): a
    procedural obese body with its arms swung into the belly over 5 frames."""
    from meshret.procedural.bodies import make_character

    ch = make_character("obese", seed=2)
    R, root = _arms_into_the_belly(5)
    g_rot, g_pos = forward_kinematics(R, root, ch.skeleton.offsets, CANONICAL_PARENTS)
    A_R, A_t = skinning_transforms(g_rot, g_pos, ch.rest_joints)
    g = torch.Generator().manual_seed(seed)
    pts = ch.vertices[::5][None] + 8.0 * torch.randn(5, ch.vertices[::5].shape[0], 3, generator=g)
    return body_sdf(ch), pts, A_R, A_t


def test_skipping_far_pieces_changes_nothing_near_the_body():
    """``skip_far`` samples the distance grid only where a piece owns surface: wherever the full query
    reads less than half the penalty (every point the push-out could move), the values and gradients are
    the same; elsewhere both read far outside."""
    from meshret.body_sdf import PENALTY

    sdf, pts, A_R, A_t = _points_around_an_obese_body(seed=1)
    pts.requires_grad_(True)
    full, skip = sdf.query(pts, A_R, A_t), sdf.query(pts, A_R, A_t, skip_far=True)
    near = full < PENALTY / 2
    assert near.float().mean() > 0.5 and (full < 0).any()
    torch.testing.assert_close(skip[near], full[near])
    assert (skip[~near] > PENALTY / 2).all()
    (g_full,) = torch.autograd.grad(full[near].sum(), pts)
    (g_skip,) = torch.autograd.grad(sdf.query(pts, A_R, A_t, skip_far=True)[near].sum(), pts)
    torch.testing.assert_close(g_skip, g_full)


@pytest.mark.parametrize("which", ["procedural", "real"])
def test_region_boxes_read_exactly_what_the_full_region_grid_reads(which):
    """Reading each piece's region grid only inside its box gives the full grid's values bit for bit:
    outside the box the grid is 0 (truth: grid_sample over every point), on points spread over and
    beyond the grid, so some lie on open (border) sides."""
    from meshret.procedural.bodies import make_character

    # AJ: its grid is built (and cached in memory) by the winding-number test above
    ch = make_character("obese", seed=3) if which == "procedural" else \
        meshret.load_character(shared_path("mixamo", "characters", "AJ.npz"))
    sdf = body_sdf(ch)
    J = len(sdf.joints)
    g = torch.rand(J, 3, 700, 3, generator=torch.Generator().manual_seed(0)) * 2.4 - 1.2
    full = torch.nn.functional.grid_sample(sdf.region, g.reshape(J, 1, 1, -1, 3), align_corners=True,
                                           padding_mode="border").reshape(J, 3, 700)
    boxed = sdf._regions_in_boxes(g)
    assert (full > 0).float().mean() > 0.01, "some points must fall where a piece owns the body"
    lo, hi = sdf.region_boxes()
    inside = ((g >= lo[:, None, None]) & (g <= hi[:, None, None])).all(-1)
    assert inside.float().mean() < 0.8, "the boxes must leave points out for the test to mean anything"
    assert torch.equal(boxed, full)


@pytest.mark.parametrize("margin", [0.5, 3.0])
def test_push_depths_and_piece_gradient_are_the_query_read_in_the_other_order(margin):
    """``push_depths`` (the distance grid first, the region grids only near the body) gives bit for bit
    ``(margin - query(skip_far=True)).clamp(min=0)``, and ``piece_gradient`` of the piece it names is the
    query's own gradient at every point inside the margin (to float rounding); points spread in, on and
    far off the body."""
    sdf, pts, A_R, A_t = _points_around_an_obese_body(seed=4)
    depth, piece = sdf.push_depths(pts, A_R, A_t, margin)
    with torch.no_grad():
        expected = (margin - sdf.query(pts, A_R, A_t, skip_far=True)).clamp(min=0.0)
    assert torch.equal(depth, expected)
    pushed = depth > 0
    assert 0.05 < pushed.float().mean() < 0.95
    assert ((piece >= 0) == pushed).all()
    fi, pi = pushed.nonzero(as_tuple=True)
    xi = pts[fi, pi][:, None].clone().requires_grad_(True)
    (reference,) = torch.autograd.grad(sdf.query(xi, A_R[fi], A_t[fi]).sum(), xi)
    # the same piece and the same arithmetic, but not always bit for bit (2 of ~1,200 rows differ by ~3e-6)
    torch.testing.assert_close(sdf.piece_gradient(pts[fi, pi], A_R[fi], A_t[fi], piece[fi, pi]), reference[:, 0],
                               rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="penalty"):
        sdf.push_depths(pts, A_R, A_t, 200.0)


@pytest.mark.parametrize("which", ["procedural", "real"])
@pytest.mark.parametrize("margin", [0.0, 0.5, 3.0])
def test_near_cells_hold_every_pair_that_can_read_under_the_margin(which, margin):
    """Every (piece, point) pair whose full grid reads give ``m_j > 0`` and a distance under ``margin``
    (truth: grid_sample of both grids at every pair) lies in a :meth:`BodySDF.near_cells` cell, on points
    spread over, near and beyond the grid (some past its border, which the border padding clamps), and
    the cells leave most pairs out."""
    from meshret.procedural.bodies import make_character

    ch = make_character("obese", seed=3) if which == "procedural" else \
        meshret.load_character(shared_path("mixamo", "characters", "AJ.npz"))
    sdf = body_sdf(ch)
    J = len(sdf.joints)
    gen = torch.Generator().manual_seed(1)
    g = torch.rand(J, 4, 1500, 3, generator=gen) * 2.2 - 1.1
    # and points on the rest surface's shell, where the distance crosses the margin
    surface = (ch.vertices[torch.randint(len(ch.vertices), (J * 4 * 500,), generator=gen)]
               + torch.randn(J * 4 * 500, 3, generator=gen) * 1.5)
    g = torch.cat([g, sdf._normalised(surface).reshape(J, 4, 500, 3)], 2)
    flat = g.reshape(J, 1, 1, -1, 3)
    m = torch.nn.functional.grid_sample(sdf.region, flat, align_corners=True, padding_mode="border").reshape(g.shape[:-1])
    s = torch.nn.functional.grid_sample(sdf.sdf.expand(J, -1, -1, -1, -1), flat, align_corners=True,
                                        padding_mode="border").reshape(g.shape[:-1])
    can = (m > 0) & (s < margin)
    near = sdf._near_pairs(sdf.lo + (g + 1.0) / 2.0 * (sdf.hi - sdf.lo), margin)  # from the points in cm
    assert can.float().mean() > 0.01, "some pairs must read under the margin for the test to mean anything"
    assert not (can & ~near).any()
    assert near.float().mean() < 0.5


def test_push_depths_of_points_far_from_every_piece_are_zero():
    """Points 10 m off the body read no near cell at all: depth 0 and no piece, not an error."""
    sdf, pts, A_R, A_t = _points_around_an_obese_body(seed=4)
    depth, piece = sdf.push_depths(pts + 1000.0, A_R, A_t, 0.5)
    assert torch.equal(depth, torch.zeros_like(depth))
    assert bool((piece == -1).all())
