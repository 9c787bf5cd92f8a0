"""The arm placement stage (meshret.nets.arm_placement) against geometry computed independently."""

from __future__ import annotations

import pytest
import torch

from meshret.kinematics import forward_kinematics
from meshret.nets.arm_placement import (PlacementOptions, contact_displacement, gaussian_smooth, place_arms,
                                        solve_arms, two_bone)
from meshret.rotations import matrix_to_6d, rotation_6d_to_matrix
from meshret.skeleton import CANONICAL_PARENTS, JOINT_INDEX


def _random_rotations(*shape, scale=0.6, seed=0):
    import roma

    g = torch.Generator().manual_seed(seed)
    return roma.rotvec_to_rotmat(scale * torch.randn(*shape, 3, generator=g))


def test_two_bone_keeps_the_bone_lengths_and_reaches_a_reachable_goal():
    g = torch.Generator().manual_seed(1)
    S = torch.randn(64, 3, generator=g) * 10
    E = S + torch.nn.functional.normalize(torch.randn(64, 3, generator=g), dim=-1) * 30
    W = E + torch.nn.functional.normalize(torch.randn(64, 3, generator=g), dim=-1) * 25
    goal = S + torch.nn.functional.normalize(torch.randn(64, 3, generator=g), dim=-1) * 40  # within 5..55
    E2, W2 = two_bone(S, E, W, goal, E + torch.randn(64, 3, generator=g))
    assert torch.allclose((E2 - S).norm(dim=-1), torch.full((64,), 30.0), atol=1e-3)
    assert torch.allclose((W2 - E2).norm(dim=-1), torch.full((64,), 25.0), atol=1e-3)
    assert torch.allclose(W2, goal, atol=1e-3)


def test_two_bone_stops_at_the_reach_on_the_goal_line():
    S, E, W = torch.zeros(1, 3), torch.tensor([[30.0, 0, 0]]), torch.tensor([[30.0, -25.0, 0]])
    goal = torch.tensor([[0.0, 0.0, 100.0]])
    _, W2 = two_bone(S, E, W, goal, E)
    assert float(W2[0, 2]) == pytest.approx(55.0, abs=0.01)
    assert float(W2[0, :2].abs().max()) < 1e-3


def test_soft_reach_eases_the_last_share_of_the_reach_and_leaves_nearer_goals_alone():
    """Soft IK (arm 30 + 25 cm, soft share 0.1: the last 5.5 cm eased): goals nearer than 49.5 cm are
    reached exactly; farther ones stop at ``49.5 + 5.5 (1 − exp(−(d − 49.5) / 5.5))``, short of the
    reach, increasing with the goal's distance, continuous at 49.5; the elbow's bend changes less per
    centimetre of the goal there than the hard solve's does."""
    S, E, W = torch.zeros(1, 3), torch.tensor([[30.0, 0, 0]]), torch.tensor([[30.0, -25.0, 0]])
    dist = torch.linspace(40.0, 70.0, 301)
    goal = torch.zeros(301, 3)
    goal[:, 2] = dist
    hint = torch.tensor([[0.0, -1.0, 20.0]]).expand(301, 3)
    E_soft, W_soft = two_bone(S.expand(301, 3), E.expand(301, 3), W.expand(301, 3), goal, hint, soft_reach=0.1)
    E_hard, W_hard = two_bone(S.expand(301, 3), E.expand(301, 3), W.expand(301, 3), goal, hint)
    reached = W_soft[:, 2]
    expect = torch.where(dist > 49.5, 49.5 + 5.5 * (1 - torch.exp(-(dist - 49.5) / 5.5)), dist)
    assert torch.allclose(reached, expect.clamp(max=55.0 - 1e-3), atol=1e-3)
    assert torch.allclose(W_soft[dist <= 49.5], W_hard[dist <= 49.5], atol=1e-4)
    assert bool((reached[1:] >= reached[:-1] - 1e-5).all()) and float(reached.max()) < 55.0
    assert torch.allclose((E_soft - S).norm(dim=-1), torch.full((301,), 30.0), atol=1e-3)
    near_end = (dist > 52.0) & (dist < 55.0)  # where the hard solve straightens the arm
    step = lambda e: (e[1:] - e[:-1]).norm(dim=-1)[near_end[1:]].max()  # noqa: E731  cm of elbow per 0.1 cm
    assert float(step(E_soft)) < 0.5 * float(step(E_hard))


def test_soft_reach_keeps_gradients_finite_for_goals_far_inside_the_reach():
    """A small soft share (0.1 % of a 55 cm arm) and goals 10-40 cm away: the eased branch is not taken,
    the solve is the hard one, and the gradient through it (a stage trained through) is finite."""
    S, E, W = torch.zeros(4, 3), torch.tensor([[30.0, 0, 0]]).expand(4, 3), torch.tensor([[30.0, -25.0, 0]]).expand(4, 3)
    goal = torch.tensor([[0.0, 0.0, 10.0], [0.0, 5.0, 20.0], [3.0, 0.0, 30.0], [0.0, 0.0, 40.0]], requires_grad=True)
    hint = torch.tensor([[0.0, -1.0, 20.0]]).expand(4, 3)
    E2, W2 = two_bone(S, E, W, goal, hint, soft_reach=0.001)
    assert torch.allclose(W2, goal.detach(), atol=1e-4)
    (E2.sum() + W2.sum()).backward()
    assert bool(torch.isfinite(goal.grad).all()), goal.grad


def test_solve_arms_puts_the_wrists_on_their_goals_and_keeps_the_rest():
    from meshret.procedural.bodies import make_character

    ch = make_character("average", seed=0)
    off = ch.skeleton.offsets
    R = _random_rotations(1, 5, 22, scale=0.4)
    root = torch.zeros(1, 5, 3)
    g_rot, g_pos = forward_kinematics(R, root, off, CANONICAL_PARENTS)
    hands = [JOINT_INDEX["LeftHand"], JOINT_INDEX["RightHand"]]
    elbows = [JOINT_INDEX["LeftForeArm"], JOINT_INDEX["RightForeArm"]]
    shoulders = [JOINT_INDEX["LeftArm"], JOINT_INDEX["RightArm"]]
    S, W = g_pos[:, :, shoulders], g_pos[:, :, hands]
    goal = S + 0.8 * (W - S) + torch.tensor([[2.0, -1.0, 2.0], [-1.0, 2.0, 1.0]])  # nearer: within reach
    out = solve_arms(R, g_rot, g_pos, goal, g_pos[:, :, elbows])
    g2_rot, g2_pos = forward_kinematics(out, root, off, CANONICAL_PARENTS)
    assert torch.allclose(g2_pos[:, :, hands], goal, atol=1e-2)
    assert torch.allclose(g2_rot[:, :, hands], g_rot[:, :, hands], atol=1e-4)  # the hands keep their orientation
    moved = {JOINT_INDEX[f"{s}{j}"] for s in ("Left", "Right") for j in ("Arm", "ForeArm", "Hand")}
    for j in range(22):
        if j not in moved:
            assert torch.allclose(out[:, :, j], R[:, :, j]), j


def test_gaussian_smoothing_keeps_a_constant_and_damps_noise():
    c = torch.full((2, 40, 3), 7.0)
    assert torch.allclose(gaussian_smooth(c, 3.0), c)
    noise = torch.randn(1, 400, 1, generator=torch.Generator().manual_seed(0))
    assert float(gaussian_smooth(noise, 3.0).std()) < 0.4 * float(noise.std())


def _frames(n):
    """(n, 3, 3) random orthonormal rows [n; t; b]."""
    return _random_rotations(n, scale=2.0, seed=3).transpose(-1, -2)


def test_contact_displacement_is_zero_when_the_target_is_the_source_moved_rigidly():
    # one hand sensor 1 radius in front of one body sensor; the target is the same scene rotated and moved
    Fb = _frames(1)[0]
    p_body = torch.tensor([0.0, 100.0, 0.0])
    p_hand = p_body + 1.0 * Fb[0] * 5.0 + 0.3 * Fb[1] * 5.0
    rows = lambda p, F: torch.cat([p[None], F], 0)  # noqa: E731
    src = torch.stack([rows(p_hand, Fb), rows(p_body, Fb)])[None, None]  # (1, 1, 2, 4, 3)
    Q = _random_rotations(1, seed=5)[0]
    t = torch.tensor([10.0, -3.0, 7.0])
    tgt = src.clone()
    tgt[..., 0, :] = src[..., 0, :] @ Q.T + t
    tgt[..., 1:, :] = src[..., 1:, :] @ Q.T
    hands, body = torch.tensor([0]), torch.tensor([1])
    radius = torch.tensor([5.0])
    delta, alpha = contact_displacement(src, tgt, hands, body, radius, radius, reach=3.0)
    assert float(alpha) == pytest.approx(1.0)
    assert float(delta.norm()) < 1e-4
    # the target's hand 4 cm off along some direction: the displacement brings it back
    v = torch.tensor([1.0, -2.0, 2.0]) * 4.0 / 3.0
    tgt2 = tgt.clone()
    tgt2[0, 0, 0, 0] += v
    delta2, _ = contact_displacement(src, tgt2, hands, body, radius, radius, reach=3.0)
    assert torch.allclose(delta2[0, 0], -v, atol=1e-4)
    # a target with twice the arm radius: the offset doubles
    delta3, _ = contact_displacement(src, tgt, hands, body, radius, 2 * radius, reach=3.0)
    expected = (p_hand - p_body) @ Q.T
    assert torch.allclose(delta3[0, 0], expected, atol=1e-3)


def test_contact_displacement_ignores_pairs_beyond_reach():
    F = _frames(1)[0]
    p_body = torch.zeros(3)
    p_hand = p_body + F[0] * 50.0  # 10 radii away
    src = torch.stack([torch.cat([p_hand[None], F]), torch.cat([p_body[None], F])])[None, None]
    tgt = src.clone()
    tgt[0, 0, 0, 0] += 20.0
    delta, alpha = contact_displacement(src, tgt, torch.tensor([0]), torch.tensor([1]), torch.tensor([5.0]),
                                        torch.tensor([5.0]), reach=3.0)
    assert float(alpha) == 0.0
    assert float(delta.norm()) == 0.0


def _bank_pair(a, b):
    from meshret.bank import CharacterBank

    bank = CharacterBank.from_characters([a, b], "paper")
    return bank.select(torch.tensor([0])), bank.select(torch.tensor([1]))


def _t_pose_scene(T):
    """An average source and an obese target (bank entries), Copy in the T-pose over ``T`` frames (no
    contacts, nothing inside), the root at the source's rest hips, the source's posed sensors:
    ``(src, tgt, root, posed, R_copy (1, T, 22, 3, 3))``."""
    from meshret.procedural.bodies import make_character
    from meshret.sensors import pose_sensors

    a, b = make_character("average", seed=0), make_character("obese", seed=1)
    src, tgt = _bank_pair(a, b)
    R_copy = torch.eye(3).repeat(1, T, 22, 1, 1)
    root = a.rest_joints[0].expand(1, T, 3).clone()
    posed = pose_sensors(src["sensors"], src["sensor_weights"], R_copy, root, src["offsets"], CANONICAL_PARENTS)
    return src, tgt, root, posed, R_copy


def test_residual_sigma_low_passes_the_incoming_residual_from_copy_and_keeps_a_steady_one():
    """Copy a T-pose, the incoming pose Copy plus a left-arm residual that is a steady turn with a
    frame-to-frame flicker on top (a windowed network's roughness), the stage's own moves off (no contacts,
    no push-out): without ``residual_sigma`` the output is the incoming pose; with it the residual's second
    difference drops many times over and its mean over the clip stays the steady turn; a residual of zero
    stays Copy."""
    import roma
    from meshret.sensors import as_layout

    T = 40
    src, tgt, root, posed, R_copy = _t_pose_scene(T)
    flicker = 0.15 * torch.tensor([(-1.0) ** t for t in range(T)])
    R = R_copy.clone()
    j = JOINT_INDEX["LeftArm"]
    R[0, :, j] = roma.rotvec_to_rotmat(torch.stack([torch.zeros(T), 0.4 + flicker, torch.zeros(T)], -1))
    q, q_copy = matrix_to_6d(R), matrix_to_6d(R_copy)
    still = dict(contact=False, push=False)
    run = lambda q_in, **o: place_arms(q_in, root, src, tgt, posed, as_layout("paper"), None,  # noqa: E731
                                       PlacementOptions(**still, **o), q_copy=q_copy)
    plain, smooth = run(q), run(q, residual_sigma=3)
    assert torch.allclose(plain, q, atol=1e-5)
    angle = lambda x: roma.rotmat_to_rotvec(rotation_6d_to_matrix(x)[0, :, j])[:, 1]  # noqa: E731
    rough = lambda y: float((y[2:] - 2 * y[1:-1] + y[:-2]).abs().mean())  # noqa: E731
    assert rough(angle(smooth)) < 0.05 * rough(angle(plain))
    assert float(angle(smooth)[5:-5].mean()) == pytest.approx(0.4, abs=0.02)
    assert torch.equal(run(q_copy, residual_sigma=3), q_copy)  # no residual: Copy exactly
    others = [i for i in range(22) if i != j]
    assert torch.equal(smooth[:, :, others], q_copy[:, :, others])  # the joints the residual leaves alone too


def test_place_arms_leaves_a_pose_without_contacts_or_penetration_unchanged():
    from meshret.procedural.bodies import make_character
    from meshret.sensors import as_layout, pose_sensors

    a, b = make_character("average", seed=0), make_character("obese", seed=1)
    src, tgt = _bank_pair(a, b)
    R = torch.eye(3).repeat(1, 6, 22, 1, 1)  # the T-pose: the hands far from the body
    root = a.rest_joints[0].expand(1, 6, 3).clone()
    posed = pose_sensors(src["sensors"], src["sensor_weights"], R, root, src["offsets"], CANONICAL_PARENTS)
    q = matrix_to_6d(R)
    out = place_arms(q, root, src, tgt, posed, as_layout("paper"), None, PlacementOptions())
    assert torch.allclose(rotation_6d_to_matrix(out), R, atol=1e-4)


def _hand_on_chest_pair(tiny_library):
    """The generated hand-on-chest clip (a hand-body contact solved on its performer's mesh) at the
    evaluation rate, its performer and another generated body: ``(motion, source, target)``."""
    from meshret.evaluate import EVAL_FPS
    from meshret.motion import Motion

    torch.set_num_threads(1)
    clip = next(c for c in tiny_library.clips if c.motion == "hand_on_chest_00")
    source = tiny_library.characters[clip.character]
    target = next(c for n, c in tiny_library.characters.items() if n != clip.character)
    return Motion(clip.root, clip.rotations, clip.fps).resample(EVAL_FPS), source, target


def test_place_arms_holds_a_generated_hand_contact_on_another_body(tiny_library):
    """A generated hand-on-chest clip (a hand-body contact, solved on the performer's own mesh) put on
    another generated body: Copy loosens the contact; placement brings the contact error down, keeps the
    torso's rotations exactly and the frame count."""
    from meshret.evaluate import MetricGeometry, pair_rows
    from meshret.retarget import Retargeter

    motion, source, target = _hand_on_chest_pair(tiny_library)
    copy = Retargeter.copy()
    out = {"Copy": copy.retarget(motion, source, target), "placed": copy.retarget(motion, source, target, place_arms=True)}
    rows = pair_rows(motion, source, target, out, geometry=MetricGeometry("paper"), penetration_stride=10)
    assert rows["Source"]["contact_error"]["n"] > 0
    c, p = rows["Copy"]["contact_error"]["value"], rows["placed"]["contact_error"]["value"]
    assert p < 0.7 * c, (c, p)
    assert out["placed"].num_frames == motion.num_frames
    torso = [JOINT_INDEX[j] for j in ("Hips", "Spine", "Spine1", "Spine2", "Neck", "Head", "LeftUpLeg", "RightLeg")]
    assert torch.allclose(out["placed"].rotations[:, torso], out["Copy"].rotations[:, torso], atol=1e-6)


def test_push_displacement_moves_the_wrist_out_along_the_tangent_plane_normal():
    """One body sample at the origin facing +x; one forearm sample 1 cm behind it: the wrist moves
    1 cm + margin along +x, the elbow not at all; a sample beyond reach is left alone."""
    from meshret.nets.arm_placement import push_displacement

    body = torch.zeros(1, 1, 1, 3)
    normal = torch.tensor([1.0, 0.0, 0.0]).reshape(1, 1, 1, 3)
    arm = torch.tensor([[-1.0, 0.2, 0.0], [-30.0, 0.0, 0.0]]).reshape(1, 1, 2, 3)
    seg, frac = torch.tensor([1, 1]), torch.ones(2)  # both on the left forearm
    elbow, wrist = push_displacement(arm, seg, frac, body, normal, torch.tensor([5.0]), margin=0.5, reach=4.0)
    assert torch.allclose(wrist[0, 0, 0], torch.tensor([1.5, 0.0, 0.0]), atol=1e-6)
    assert float(elbow.abs().max()) == 0.0 and float(wrist[0, 0, 1].abs().max()) == 0.0


def test_cli_place_arms_writes_what_the_python_call_gives(tmp_path, tiny_library):
    """``meshret retarget --ckpt none --refine 0 --place-arms`` through the real CLI on generated
    characters written as GLB files: the written clip is ``Retargeter.retarget(place_arms=True)``'s
    (after the BVH round trip), has the input's frames, and is not Copy."""
    import subprocess
    import sys

    import meshret
    from meshret.io.gltf import write_gltf_animation
    from meshret.motion import Motion
    from meshret.retarget import Retargeter

    clip = next(c for c in tiny_library.clips if c.motion == "hand_on_chest_00")
    source = tiny_library.characters[clip.character]
    target = next(c for n, c in tiny_library.characters.items() if n != clip.character)
    motion = Motion(clip.root, clip.rotations, clip.fps, list(meshret.CANONICAL_JOINTS), name="clip")
    write_gltf_animation(tmp_path / "src.glb", source, motion)
    write_gltf_animation(tmp_path / "tgt.glb", target, motion.slice(0, 2))
    proc = subprocess.run([sys.executable, "-m", "meshret", "retarget", "--ckpt", "none", "--refine", "0",
                           "--place-arms", "--motion", str(tmp_path / "src.glb"), "--target", str(tmp_path / "tgt.glb"),
                           "--out", str(tmp_path / "out.bvh")], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "with Copy + arm placement" in proc.stdout.splitlines()[0]
    out = meshret.load_motion(tmp_path / "out.bvh")
    clip_in = meshret.load_motion(tmp_path / "src.glb")
    a, b = meshret.load_character(tmp_path / "src.glb"), meshret.load_character(tmp_path / "tgt.glb")
    placed = Retargeter.copy().retarget(clip_in, a, b, place_arms=True)
    copy = Retargeter.copy().retarget(clip_in, a, b)
    assert out.num_frames == clip_in.num_frames
    R_out, R_api = rotation_6d_to_matrix(out.rotations), rotation_6d_to_matrix(placed.rotations)
    assert (R_out - R_api).abs().max() < 1e-3
    assert (rotation_6d_to_matrix(copy.rotations) - R_api).abs().max() > 1e-2


def _dense_contact_displacement(ps, pt, hands, body, rs, rt, reach, vs, vt, margin):
    """The stage's step 1 written out densely over every (hand, body) pair: the reference the pair-sparse
    implementation must reproduce."""
    B, T = ps.shape[:2]
    out = torch.zeros(B, T, 3)
    alpha = torch.zeros(B, T)
    for b in range(B):
        for t in range(T):
            num, den, top = torch.zeros(3), 0.0, 0.0
            for k in hands.tolist():
                for l in body.tolist():
                    if k == l or not (vs[b, k] and vs[b, l] and vt[b, k] and vt[b, l]):
                        continue
                    w = min(max(reach - float((ps[b, t, k, 0] - ps[b, t, l, 0]).norm()) / float(rs[b]), 0.0), 1.0)
                    if w == 0.0:
                        continue
                    o = ps[b, t, l, 1:] @ (ps[b, t, k, 0] - ps[b, t, l, 0])  # in l's frame [n; t; b]
                    o[0] = max(float(o[0]), 0.0)
                    o = o * float(rt[b] / rs[b])
                    o[0] = max(float(o[0]), margin * float(rt[b]))
                    goal = pt[b, t, l, 0] + pt[b, t, l, 1:].T @ o
                    num += w * (goal - pt[b, t, k, 0])
                    den += w
                    top = max(top, w)
            out[b, t] = num / max(den, 1e-6)
            alpha[b, t] = top
    return out, alpha


@pytest.mark.parametrize("margin", [0.0, 0.4])
def test_contact_displacement_equals_the_dense_sum_over_every_pair(margin):
    g = torch.Generator().manual_seed(3)
    B, T, S = 2, 3, 14

    def posed():
        p = torch.randn(B, T, S, 4, 3, generator=g) * 4.0
        p[..., 1:, :] = torch.linalg.qr(torch.randn(B, T, S, 3, 3, generator=g))[0]
        return p

    ps, pt = posed(), posed()
    hands, body = torch.arange(0, 5), torch.arange(3, 14)  # overlapping on purpose: a sensor is not its own pair
    rs, rt = torch.tensor([2.0, 2.6]), torch.tensor([2.4, 1.8])
    vs, vt = torch.rand(B, S, generator=g) > 0.15, torch.rand(B, S, generator=g) > 0.15
    delta, alpha = contact_displacement(ps, pt, hands, body, rs, rt, 3.0, vs, vt, margin)
    ref, ref_alpha = _dense_contact_displacement(ps, pt, hands, body, rs, rt, 3.0, vs, vt, margin)
    assert (ref_alpha > 0).sum() >= 3  # the scene has contacts to transfer
    torch.testing.assert_close(alpha, ref_alpha, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(delta, ref, atol=1e-4, rtol=1e-4)


def test_place_arms_gradient_matches_finite_differences_on_a_held_contact(tiny_library):
    """The stage is a layer of meshret_light_placed: the gradient of the placed hands' positions with
    respect to the incoming rotations is the finite-difference one, on frames where a contact is held."""
    from meshret.motion import Motion
    from meshret.sensors import as_layout, pose_sensors

    torch.set_num_threads(1)
    clip = next(c for c in tiny_library.clips if c.motion == "hand_on_chest_00")
    source = tiny_library.characters[clip.character]
    target = next(c for n, c in tiny_library.characters.items() if n != clip.character)
    m = Motion(clip.root, clip.rotations, clip.fps).resample(30.0)
    mid = m.num_frames // 2
    q0, root = m.rotations[None, mid - 4:mid + 4].clone(), m.root[None, mid - 4:mid + 4].clone()
    src, tgt = _bank_pair(source, target)
    posed_src = pose_sensors(src["sensors"], src["sensor_weights"], rotation_6d_to_matrix(q0), root,
                             src["offsets"], CANONICAL_PARENTS)
    opts = PlacementOptions(push=False, sigma=1.0)
    layout = as_layout("paper")
    hands = [JOINT_INDEX["LeftHand"], JOINT_INDEX["RightHand"]]

    def hand_positions(q):
        out = place_arms(q, root, src, tgt, posed_src, layout, None, opts)
        _, pos = forward_kinematics(rotation_6d_to_matrix(out), root, tgt["offsets"][:, None], CANONICAL_PARENTS)
        return pos[:, :, hands]

    placed = hand_positions(q0)
    assert (placed - _hand_positions_copy(q0, root, tgt, hands)).norm(dim=-1).max() > 0.5  # a contact moved a hand
    direction = torch.randn(placed.shape, generator=torch.Generator().manual_seed(0))
    q = q0.clone().requires_grad_(True)
    (g,) = torch.autograd.grad((hand_positions(q) * direction).sum(), q)
    arm = JOINT_INDEX["RightArm"], JOINT_INDEX["LeftArm"], JOINT_INDEX["RightForeArm"]
    for j in arm:
        for c in (0, 4):
            e = torch.zeros_like(q0)
            e[:, :, j, c] = 1e-2
            fd = ((hand_positions(q0 + e) - hand_positions(q0 - e)) * direction).sum() / 2e-2
            an = (g * e).sum() / 1e-2
            assert abs(float(fd) - float(an)) <= 0.05 * abs(float(fd)) + 0.05, (j, c, float(fd), float(an))


def _hand_positions_copy(q, root, tgt, hands):
    _, pos = forward_kinematics(rotation_6d_to_matrix(q), root, tgt["offsets"][:, None], CANONICAL_PARENTS)
    return pos[:, :, hands]


def test_every_nth_frame_keeps_the_ends_and_interpolation_is_exact_on_a_linear_signal():
    from meshret.nets.arm_placement import every_nth_frame, interpolate_frames

    assert every_nth_frame(10, 3).tolist() == [0, 3, 6, 9]
    assert every_nth_frame(11, 3).tolist() == [0, 3, 6, 9, 10]
    assert every_nth_frame(5, 1).tolist() == list(range(5))
    T = 11
    idx = every_nth_frame(T, 4)
    t = torch.arange(T, dtype=torch.float32)
    line = torch.stack([2.0 * t - 1.0, -0.5 * t], -1)[None, :, None]  # (1, T, 1, 2)
    torch.testing.assert_close(interpolate_frames(line[:, idx], idx, T), line)
    # a single frame is held
    one = torch.tensor([[[3.0]]])
    assert interpolate_frames(one, torch.tensor([0]), 1).tolist() == [[[3.0]]]


def test_contact_transfer_mirrors_a_hand_sunk_into_the_source_body():
    """A source hand 1.5 radii *behind* its body sensor (inside the source's body): cut, the target's
    hand would sit on the surface; mirrored, it sits 1.5 radii in front, so the pair keeps its distance."""
    Fb = _frames(1)[0]
    p_body = torch.tensor([0.0, 100.0, 0.0])
    r = 4.0
    p_hand = p_body - 1.5 * r * Fb[0] + 0.5 * r * Fb[1]
    rows = lambda p, F: torch.cat([p[None], F], 0)  # noqa: E731
    src = torch.stack([rows(p_hand, Fb), rows(p_body, Fb)])[None, None]
    tgt = src.clone()
    tgt[0, 0, 0, 0] = p_body + 3.0 * r * Fb[0]  # the target's hand somewhere in front
    hands, body, radius = torch.tensor([0]), torch.tensor([1]), torch.tensor([r])
    cut, _ = contact_displacement(src, tgt, hands, body, radius, radius, reach=3.0)
    mirrored, _ = contact_displacement(src, tgt, hands, body, radius, radius, reach=3.0, mirror=True)
    goal_cut, goal_mirror = tgt[0, 0, 0, 0] + cut[0, 0], tgt[0, 0, 0, 0] + mirrored[0, 0]
    torch.testing.assert_close(goal_cut, p_body + 0.5 * r * Fb[1], atol=1e-4, rtol=0)
    torch.testing.assert_close(goal_mirror, p_body + 1.5 * r * Fb[0] + 0.5 * r * Fb[1], atol=1e-4, rtol=0)
    assert float((goal_mirror - p_body).norm()) == pytest.approx(float((p_hand - p_body).norm()), abs=1e-4)


def test_a_strided_placement_is_close_to_the_every_frame_one(tiny_library):
    """Contacts and push-outs on every 3rd frame, interpolated: the wrists land within a few millimetres
    of the every-frame placement on a generated contact clip (its displacements are low-passed anyway)."""
    from meshret.motion import Motion
    from meshret.retarget import Retargeter

    torch.set_num_threads(1)
    clip = next(c for c in tiny_library.clips if c.motion == "hand_on_chest_00")
    source = tiny_library.characters[clip.character]
    target = next(c for n, c in tiny_library.characters.items() if n != clip.character)
    motion = Motion(clip.root, clip.rotations, clip.fps).resample(30.0)
    copy = Retargeter.copy()
    every = copy.retarget(motion, source, target, place_arms={"stride": 1})
    strided = copy.retarget(motion, source, target, place_arms={"stride": 3})
    plain = copy.retarget(motion, source, target)
    off = target.skeleton.offsets
    wrists = [JOINT_INDEX["LeftHand"], JOINT_INDEX["RightHand"]]
    pos = {k: forward_kinematics(rotation_6d_to_matrix(m.rotations), m.root, off, CANONICAL_PARENTS)[1][:, wrists]
           for k, m in (("every", every), ("strided", strided), ("plain", plain))}
    moved = (pos["every"] - pos["plain"]).norm(dim=-1).max()
    gap = (pos["strided"] - pos["every"]).norm(dim=-1)
    assert moved > 1.0, moved  # the placement did move a wrist
    assert gap.mean() < 0.05 * moved and gap.max() < 0.25 * moved, (gap.mean(), gap.max(), moved)


def test_the_source_posed_on_the_strided_frames_alone_gives_the_same_placement(tiny_library):
    """place_arms reads the source on every stride-th frame only: handing it just those frames gives
    the same rotations as handing it the whole clip; any other frame count is refused."""
    from meshret.bank import CharacterBank
    from meshret.body_sdf import body_sdf
    from meshret.nets.arm_placement import every_nth_frame
    from meshret.sensors import as_layout, pose_sensors
    from meshret.sensors.samples import stack_samples

    torch.set_num_threads(1)
    clip = next(c for c in tiny_library.clips if c.motion == "hand_on_chest_00")
    source = tiny_library.characters[clip.character]
    target = next(c for n, c in tiny_library.characters.items() if n != clip.character)
    bank = CharacterBank.from_characters([source, target], "paper")
    src, tgt = bank.select(torch.tensor([0])), bank.select(torch.tensor([1]))
    q, root = clip.rotations[None, :40], clip.root[None, :40]
    opts = PlacementOptions(stride=3, mirror=True, passes=2, arm_samples=64)
    posed = pose_sensors(src["sensors"], src["sensor_weights"], rotation_6d_to_matrix(q), root, src["offsets"],
                         CANONICAL_PARENTS)
    idx = every_nth_frame(40, 3)
    smp = stack_samples([target], n_arm=64, n_body=128, seed=0)
    args = (as_layout("paper"), (smp.rows, smp.weights, smp.n_arm), opts)
    whole = place_arms(q, root, src, tgt, posed, *args, sdf=body_sdf(target))
    strided = place_arms(q, root, src, tgt, posed[:, idx], *args, sdf=body_sdf(target))
    assert not torch.allclose(whole, q, atol=1e-3), "the placement must move something for this to mean anything"
    assert torch.equal(whole, strided)
    with pytest.raises(ValueError, match="posed_src has 20 frames"):
        place_arms(q, root, src, tgt, posed[:, :20], *args, sdf=body_sdf(target))


def test_hold_peaks_holds_a_brief_touch_over_its_window_and_leaves_a_long_one_alone():
    from meshret.nets.arm_placement import hold_peaks

    alpha = torch.zeros(1, 20, 2)
    alpha[0, 10, 1] = 1.0  # a one-frame touch on the right
    alpha[0, 3, 0], alpha[0, 5, 0] = 0.5, 0.7  # two weaker ones on the left
    value = torch.arange(20.0).reshape(1, 20, 1, 1).expand(1, 20, 2, 3) * alpha[..., None]
    held_alpha, held_value = hold_peaks(alpha, value, 3)
    expected = torch.zeros(20)
    expected[7:14] = 1.0
    assert torch.equal(held_alpha[0, :, 1], expected)
    assert torch.equal(held_value[0, :, 1, 0], 10.0 * expected)  # the touch's own displacement, not a blend
    # the stronger touch wins inside its window; frames 0-1 see only the weaker one
    assert held_alpha[0, :9, 0].tolist() == pytest.approx([0.5, 0.5] + [0.7] * 7)
    assert held_alpha[0, 9:, 0].abs().max() == 0
    # a contact held on every frame keeps each frame's own displacement (the nearest frame wins a tie)
    steady, moving = torch.ones(1, 6), torch.arange(6.0).reshape(1, 6, 1)
    assert torch.equal(hold_peaks(steady, moving, 2)[1], moving)
    assert hold_peaks(alpha, value, 0)[1] is value


def _pair(hand, body, src_hand, src_body):
    """Posed (1, 1, 2, 4, 3) sensors: one hand sensor (index 0) and one body sensor (index 1)."""
    def posed(h, b):
        p = torch.zeros(1, 1, 2, 4, 3)
        p[0, 0, 0, 0], p[0, 0, 1, 0] = torch.tensor(h), torch.tensor(b)
        return p
    return posed(src_hand, src_body), posed(hand, body)


def _brief_touch(tiny_library):
    """A generated hand-on-chest clip's frame with the most source contact pairs held for 3 frames between
    20 frames each side of one with none: ``(source, target, clip, geometry)``."""
    from meshret.evaluate import MetricGeometry, pose
    from meshret.motion import Motion

    torch.set_num_threads(1)
    clip = next(c for c in tiny_library.clips if c.motion == "hand_on_chest_00")
    source = tiny_library.characters[clip.character]
    target = next(c for n, c in tiny_library.characters.items() if n != clip.character)
    motion = Motion(clip.root, clip.rotations, clip.fps).resample(30.0)
    geometry = MetricGeometry("paper")
    posed = pose(source, motion, geometry, 1000)
    hands, body = geometry.hand_sensors, geometry.body_sensors
    near = (torch.cdist(posed.sensors[:, hands], posed.sensors[:, body]) < 2.0 * float(source.arm_radius)).sum((1, 2))
    touch, rest = int(near.argmax()), int(near.argmin())
    assert int(near[rest]) == 0 < int(near[touch])
    order = [rest] * 20 + [touch] * 3 + [rest] * 20
    return source, target, Motion(motion.root[order], motion.rotations[order], 30.0), geometry


def test_a_brief_touch_is_reached_when_held_and_averaged_away_when_not(tiny_library):
    """A hand-on-chest pose held for 3 frames between arms-down frames: the low-pass leaves the plain
    placement a fraction of the pull on those frames; ``contact_hold`` reaches the contact there."""
    from meshret.evaluate import pose
    from meshret.metrics import contact_error
    from meshret.retarget import Retargeter

    source, target, brief, geometry = _brief_touch(tiny_library)
    hands, body = geometry.hand_sensors, geometry.body_sensors
    copy = Retargeter.copy()
    opts = {"push": False, "stride": 1}
    out = {"plain": copy.retarget(brief, source, target, place_arms=opts),
           "held": copy.retarget(brief, source, target, place_arms={**opts, "contact_hold": 6})}
    src_posed = pose(source, brief, geometry, 1000)
    out["Copy"] = copy.retarget(brief, source, target)
    errors = {}
    for name, m in out.items():
        p = pose(target, m, geometry, 1000)
        e, n = contact_error(src_posed.sensors, p.sensors, hands, body, src_posed.valid, p.valid,
                             float(source.arm_radius), float(target.arm_radius))
        assert n > 0
        errors[name] = float(e)
    assert errors["held"] < 0.5 * errors["plain"], errors
    assert errors["held"] < 0.5 * errors["Copy"], errors


def test_arms_toward_copy_moves_each_sides_arm_joints_alone_by_its_share():
    from meshret.nets.arm_placement import arms_toward_copy

    q, q_copy = matrix_to_6d(_random_rotations(2, 5, 22, seed=1)), matrix_to_6d(_random_rotations(2, 5, 22, seed=2))
    zero, one = torch.zeros(2, 5, 2), torch.ones(2, 5, 2)
    assert torch.equal(arms_toward_copy(q, q_copy, zero), q)
    left = [JOINT_INDEX[f"Left{n}"] for n in ("Shoulder", "Arm", "ForeArm", "Hand")]
    right = [JOINT_INDEX[f"Right{n}"] for n in ("Shoulder", "Arm", "ForeArm", "Hand")]
    rest = [j for j in range(22) if j not in left + right]
    out = arms_toward_copy(q, q_copy, one)
    assert torch.equal(out[:, :, left + right], q_copy[:, :, left + right])
    assert torch.equal(out[:, :, rest], q[:, :, rest])
    half_left = torch.stack([torch.full((2, 5), 0.5), torch.zeros(2, 5)], -1)
    out = arms_toward_copy(q, q_copy, half_left)
    assert torch.allclose(out[:, :, left], 0.5 * (q + q_copy)[:, :, left])
    assert torch.equal(out[:, :, right + rest], q[:, :, right + rest])


def test_copy_near_contacts_places_the_hands_from_copy_where_the_source_hand_is_near_its_body(tiny_library):
    """With every source pair within reach (a huge reach: the contact strength is 1 on every frame),
    ``copy_near_contacts: 1`` places from Copy's arms whatever the incoming arms are (bit for bit what
    Copy through the same stage gives); 0 leaves the incoming arms; on the T-pose (no source hand near
    the body) the option changes nothing."""
    from meshret.sensors import as_layout, pose_sensors

    torch.set_num_threads(1)
    clip = next(c for c in tiny_library.clips if c.motion == "hand_on_chest_00")
    source = tiny_library.characters[clip.character]
    target = next(c for n, c in tiny_library.characters.items() if n != clip.character)
    src, tgt = _bank_pair(source, target)
    q_copy, root = clip.rotations[None, :24], clip.root[None, :24]
    arms = [JOINT_INDEX[f"{s}{n}"] for s in ("Left", "Right") for n in ("Arm", "ForeArm")]
    residual = torch.zeros_like(q_copy)
    residual[:, :, arms] = 0.3 * torch.randn(1, 24, len(arms), 6, generator=torch.Generator().manual_seed(0))
    q = matrix_to_6d(rotation_6d_to_matrix(q_copy + residual))
    posed = pose_sensors(src["sensors"], src["sensor_weights"], rotation_6d_to_matrix(q_copy), root, src["offsets"],
                         CANONICAL_PARENTS)
    layout = as_layout("paper")
    near = PlacementOptions(reach=1e3, passes=1, copy_near_contacts=1.0)
    from_copy = place_arms(q_copy, root, src, tgt, posed, layout, None, near, q_copy=q_copy)
    assert torch.equal(place_arms(q, root, src, tgt, posed, layout, None, near, q_copy=q_copy), from_copy)
    off = PlacementOptions(reach=1e3, passes=1, copy_near_contacts=0.0)
    assert not torch.allclose(place_arms(q, root, src, tgt, posed, layout, None, off, q_copy=q_copy), from_copy, atol=1e-3)
    R = torch.eye(3).repeat(1, 6, 22, 1, 1)  # the T-pose: the hands far from the body, contact strength 0
    t_root = source.rest_joints[0].expand(1, 6, 3).clone()
    t_posed = pose_sensors(src["sensors"], src["sensor_weights"], R, t_root, src["offsets"], CANONICAL_PARENTS)
    t_q = matrix_to_6d(rotation_6d_to_matrix(matrix_to_6d(R) + residual[:, :6]))
    gated = place_arms(t_q, t_root, src, tgt, t_posed, layout, None, PlacementOptions(copy_near_contacts=1.0),
                       q_copy=matrix_to_6d(R))
    assert torch.equal(gated, place_arms(t_q, t_root, src, tgt, t_posed, layout, None, PlacementOptions()))


def _sunk_left_arm(target, frames=8, angle=2.0):
    """A target posed in its T-pose except the left upper arm swung down and across (``angle`` rad about
    the forward axis), into the torso; (q (1, T, 22, 6), q_copy (T-pose), root)."""
    import roma

    R = torch.eye(3).repeat(1, frames, 22, 1, 1)
    turn = roma.rotvec_to_rotmat(torch.tensor([0.0, 0.0, -angle]))
    R_sunk = R.clone()
    R_sunk[:, :, JOINT_INDEX["LeftArm"]] = turn
    root = target.rest_joints[0].expand(1, frames, 3).clone()
    return matrix_to_6d(R_sunk), matrix_to_6d(R), root


def test_arm_sink_depths_read_each_side_alone_and_are_zero_with_the_arms_out():
    from meshret.bank import CharacterBank
    from meshret.body_sdf import body_sdf
    from meshret.nets.arm_placement import arm_sample_segments, arm_sink_depths
    from meshret.procedural.bodies import make_character
    from meshret.sensors.fk import rest_positions_from_offsets
    from meshret.sensors.samples import stack_samples

    torch.set_num_threads(1)
    target = make_character("obese", seed=1)
    tgt = CharacterBank.from_characters([target], "paper").select(torch.tensor([0]))
    smp = stack_samples([target], n_arm=128, n_body=64, seed=0)
    seg, _ = arm_sample_segments(smp.weights[0], smp.rows[0], tgt["offsets"][0], smp.n_arm)
    rest = rest_positions_from_offsets(tgt["offsets"], CANONICAL_PARENTS)
    sdf = body_sdf(target)
    q_sunk, q_out, root = _sunk_left_arm(target)
    out = arm_sink_depths(rotation_6d_to_matrix(q_out), root, tgt, smp.rows, smp.weights, smp.n_arm, seg, sdf, rest)
    sunk = arm_sink_depths(rotation_6d_to_matrix(q_sunk), root, tgt, smp.rows, smp.weights, smp.n_arm, seg, sdf, rest)
    assert out.shape == (1, 8, 2) and torch.equal(out, torch.zeros_like(out))  # the T-pose: both arms outside
    assert (sunk[..., 0] > 0.5).all(), sunk  # the left arm inside the torso, by more than half a cm on average
    assert torch.equal(sunk[..., 1], out[..., 1])  # the right arm has not moved
    # the mean depth is the grid's depth of the left arm's samples averaged over them (zeros outside)
    from meshret.kinematics import skinning_transforms
    from meshret.sensors import pose_sensors

    fk = forward_kinematics(rotation_6d_to_matrix(q_sunk), root, tgt["offsets"][:, None], CANONICAL_PARENTS)
    posed = pose_sensors(smp.rows[:, :smp.n_arm], smp.weights[:, :smp.n_arm], rotation_6d_to_matrix(q_sunk), root,
                         tgt["offsets"], CANONICAL_PARENTS, frames=False, global_transforms=fk)
    A_R, A_t = skinning_transforms(*fk, rest[:, None])
    inside = (-sdf.query(posed[0, :, :, 0], A_R[0], A_t[0])).clamp(min=0)  # (T, P) cm, the grid read directly
    left = (seg // 2) == 0
    assert torch.allclose(sunk[0, :, 0], inside[:, left].mean(-1), atol=1e-4)
    # and with inside_share, the share of those samples the grid puts inside (what the penetration counts)
    share = arm_sink_depths(rotation_6d_to_matrix(q_sunk), root, tgt, smp.rows, smp.weights, smp.n_arm, seg, sdf, rest,
                            inside_share=True)
    assert torch.allclose(share[0, :, 0], (inside[:, left] > 0).float().mean(-1), atol=1e-6)
    assert (share[0, :, 0] > 0.2).all() and torch.equal(share[..., 1], torch.zeros_like(share[..., 1]))


def _sunk_arm_scene():
    """An average source and an obese target (bank entries), the target's sunk left arm against Copy's
    T-pose (:func:`_sunk_left_arm`), the source's posed sensors and the target's surface samples."""
    from meshret.bank import CharacterBank
    from meshret.procedural.bodies import make_character
    from meshret.sensors import pose_sensors
    from meshret.sensors.samples import stack_samples

    torch.set_num_threads(1)
    source, target = make_character("average", seed=0), make_character("obese", seed=1)
    bank = CharacterBank.from_characters([source, target], "paper")
    src, tgt = bank.select(torch.tensor([0])), bank.select(torch.tensor([1]))
    q_sunk, q_copy, root = _sunk_left_arm(target)
    posed = pose_sensors(src["sensors"], src["sensor_weights"], rotation_6d_to_matrix(q_copy), root, src["offsets"],
                         CANONICAL_PARENTS)
    smp = stack_samples([target], n_arm=128, n_body=64, seed=0)
    return src, tgt, target, q_sunk, q_copy, root, posed, smp


def test_the_sink_guard_puts_an_arm_sunk_deeper_than_copys_back_and_leaves_the_other():
    """An incoming left arm swung into the torso, Copy's arms out (the T-pose), the stage's own moves
    off (no contacts, a vanishing push-out): with ``sink_guard`` (mean depth) the left arm is Copy's again
    and the right arm is the incoming one; without it the left arm stays in the body."""
    from meshret.body_sdf import body_sdf
    from meshret.sensors import as_layout

    src, tgt, target, q_sunk, q_copy, root, posed, smp = _sunk_arm_scene()
    args = (as_layout("paper"), (smp.rows, smp.weights, smp.n_arm))
    still = dict(contact=False, passes=1, max_push=1e-9, stride=1)
    guarded = place_arms(q_sunk, root, src, tgt, posed, *args, PlacementOptions(**still, sink_guard=0.1),
                         sdf=body_sdf(target), q_copy=q_copy)
    plain = place_arms(q_sunk, root, src, tgt, posed, *args, PlacementOptions(**still), sdf=body_sdf(target),
                       q_copy=q_copy)
    left = [JOINT_INDEX[f"Left{n}"] for n in ("Shoulder", "Arm", "ForeArm", "Hand")]
    rest = [j for j in range(22) if j not in left]
    R_g, R_p = rotation_6d_to_matrix(guarded), rotation_6d_to_matrix(plain)
    assert torch.allclose(R_g[:, :, left], rotation_6d_to_matrix(q_copy)[:, :, left], atol=1e-5)
    assert torch.allclose(R_g[:, :, rest], R_p[:, :, rest], atol=1e-6)
    assert torch.allclose(R_p, rotation_6d_to_matrix(q_sunk), atol=1e-4)  # nothing else moved the sunk arm


@pytest.mark.parametrize("bad, message", [({"sink_share_search": 1.5}, "sink_share_search: expected a share"),
                                          ({"sink_share_search": -0.1}, "sink_share_search: expected a share"),
                                          ({"sink_steps": 0}, "sink_steps: expected a whole number"),
                                          ({"soft_reach": 0.8}, "soft_reach: expected a share"),
                                          ({"straight_hint": -1.0}, "straight_hint: expected"),
                                          ({"residual_sigma": -1.0}, "residual_sigma: expected"),
                                          ({"direction_search": -0.1}, "direction_search: expected a cosine"),
                                          ({"direction_spares_contacts": 1.5}, "direction_spares_contacts: expected"),
                                          ({"arm_sampling": "volume"}, "arm_sampling: expected one of 'area', 'vertex'")])
def test_sink_search_options_name_the_bad_key(bad, message):
    from meshret.errors import ConfigError

    with pytest.raises(ConfigError, match=message):
        PlacementOptions(**bad)


def _sink_geometry(target):
    """What :func:`arm_sink_depths` reads of a target besides the pose: ``(tgt, rows, weights, n_arm, seg,
    sdf, rest)`` (128 arm samples)."""
    from meshret.bank import CharacterBank
    from meshret.body_sdf import body_sdf
    from meshret.nets.arm_placement import arm_sample_segments
    from meshret.sensors.fk import rest_positions_from_offsets
    from meshret.sensors.samples import stack_samples

    tgt = CharacterBank.from_characters([target], "paper").select(torch.tensor([0]))
    smp = stack_samples([target], n_arm=128, n_body=64, seed=0)
    seg, _ = arm_sample_segments(smp.weights[0], smp.rows[0], tgt["offsets"][0], smp.n_arm)
    rest = rest_positions_from_offsets(tgt["offsets"], CANONICAL_PARENTS)
    return tgt, smp.rows, smp.weights, smp.n_arm, seg, body_sdf(target), rest


def test_sink_search_goes_back_towards_copy_only_as_far_as_the_body_asks():
    """The sunk left arm against Copy's T-pose: the share is the least of 0, 1/4, …, 1 at which the arm's
    inside share (read again here at every step) is within the tolerance of Copy's; the right arm, which
    did not move, keeps 0; an arm no deeper than Copy's keeps 0."""
    from meshret.nets.arm_placement import arm_sink_depths, arms_toward_copy, sink_search_share
    from meshret.procedural.bodies import make_character

    torch.set_num_threads(1)
    target = make_character("obese", seed=1)
    geo = _sink_geometry(target)
    q_sunk, q_out, root = _sunk_left_arm(target, frames=4)

    def inside(q):
        return arm_sink_depths(rotation_6d_to_matrix(q), root, *geo, inside_share=True)

    for tol in (0.0, 0.05, 0.2):
        share = sink_search_share(q_sunk, q_out, root, *geo, tol, 4)
        assert torch.equal(share[..., 1], torch.zeros(1, 4))
        levels = torch.stack([inside(arms_toward_copy(q_sunk, q_out, torch.full((1, 4, 2), k / 4)))[..., 0]
                              for k in range(5)])  # (5, 1, T)
        ok = levels <= inside(q_out)[..., 0] + tol
        least = torch.where(ok.any(0), ok.float().argmax(0) / 4.0, torch.ones(1, 4))
        assert torch.equal(share[..., 0], least)
    assert (sink_search_share(q_sunk, q_out, root, *geo, 0.0, 4)[..., 0] > 0).all()
    assert torch.equal(sink_search_share(q_out, q_sunk, root, *geo, 0.0, 4), torch.zeros(1, 4, 2))


def test_place_arms_with_sink_search_takes_the_sunk_arm_out_as_far_as_the_search_says():
    """Through :func:`place_arms` (the stage's own moves off, as in the guard test): the left arm is the
    incoming one moved towards Copy's by the search's share, out of the body within the tolerance; the
    right arm is the incoming one."""
    from meshret.body_sdf import body_sdf
    from meshret.nets.arm_placement import arm_sink_depths, arms_toward_copy, sink_search_share
    from meshret.sensors import as_layout

    src, tgt, target, q_sunk, q_copy, root, posed, smp = _sunk_arm_scene()
    sdf = body_sdf(target)
    still = dict(contact=False, passes=1, max_push=1e-9, stride=1)
    out = place_arms(q_sunk, root, src, tgt, posed, as_layout("paper"), (smp.rows, smp.weights, smp.n_arm),
                     PlacementOptions(**still, sink_share_search=0.02), sdf=sdf, q_copy=q_copy)
    geo = _sink_geometry(target)
    share = sink_search_share(q_sunk, q_copy, root, *geo, 0.02, 4)
    assert (share[..., 0] > 0).all() and torch.equal(share[..., 1], torch.zeros_like(share[..., 1]))
    expected = arms_toward_copy(q_sunk, q_copy, share)  # a constant share: the low-pass leaves it
    assert torch.allclose(rotation_6d_to_matrix(out), rotation_6d_to_matrix(expected), atol=1e-5)
    before = arm_sink_depths(rotation_6d_to_matrix(q_sunk), root, *geo, inside_share=True)[..., 0]
    after = arm_sink_depths(rotation_6d_to_matrix(out), root, *geo, inside_share=True)[..., 0]
    assert (before > 0.2).all() and (after <= 0.02 + 1e-6).all(), (before, after)


def test_smooth_correction_low_passes_the_change_and_keeps_the_incoming_motion():
    """A change to an incoming pose is low-passed over time (what ``residual_sigma`` does to the network's
    residual on Copy): a frame-to-frame noisy correction on the left arm loses most of its second
    difference, a constant one comes through as it is, joints not changed keep the incoming rotations,
    and sigma None or 0 gives the changed pose bit for bit."""
    from meshret.nets.arm_placement import smooth_correction

    T = 40
    t = torch.linspace(0.0, 1.0, T)[:, None, None]
    base = torch.randn(1, 22, 3, generator=torch.Generator().manual_seed(1)) * 0.4
    R_in = _random_rotations(1, 1, 22) @ __import__("roma").rotvec_to_rotmat(base * t)[None]  # (1, T, 22, 3, 3)
    q_in = matrix_to_6d(R_in)
    noise = 0.15 * torch.randn(T, 3, generator=torch.Generator().manual_seed(2))
    steady = torch.tensor([0.3, -0.2, 0.1])
    R_out = R_in.clone()
    arm, fore = JOINT_INDEX["LeftArm"], JOINT_INDEX["LeftForeArm"]
    R_out[0, :, arm] = __import__("roma").rotvec_to_rotmat(steady + noise) @ R_in[0, :, arm]
    q_out = matrix_to_6d(R_out)
    q_out[0, :, fore] = q_in[0, :, fore] + torch.tensor([0.05, -0.02, 0.01, 0.0, 0.03, -0.04])  # constant in 6D
    for off in (None, 0.0):
        assert smooth_correction(q_in, q_out, off) is q_out
    res = smooth_correction(q_in, q_out, 3.0)
    untouched = [j for j in range(22) if j not in (arm, fore)]
    assert torch.allclose(res[:, :, untouched], q_in[:, :, untouched], atol=1e-6)
    constant = matrix_to_6d(rotation_6d_to_matrix(q_out[:, :, fore]))
    assert torch.allclose(res[:, :, fore], constant, atol=1e-5)

    def roughness(q):
        d = q[0, :, arm] - q_in[0, :, arm]
        return float((d[2:] - 2 * d[1:-1] + d[:-2]).norm(dim=-1).mean())

    assert roughness(res) < 0.2 * roughness(q_out), (roughness(res), roughness(q_out))
    # the steady part of the correction stays: the mean change over the clip is kept
    assert torch.allclose((res - q_in)[0, 5:-5, arm].mean(0), (q_out - q_in)[0, 5:-5, arm].mean(0), atol=0.04)


def test_direction_search_goes_back_towards_copy_only_as_far_as_the_hand_directions_ask():
    """Copy on the source's own skeleton points the hands exactly as the source does (the metric's cosine
    1); with the left arm swung away the search gives, per frame, the pair of shares with the least sum
    (then the least larger one) whose hand-direction cosine (read again here with the metric) is within
    the tolerance of Copy's: the left side moves, the right one, already Copy's, keeps 0."""
    import roma

    from meshret.metrics.posture import hand_direction_cosine_per_frame
    from meshret.nets.arm_placement import arms_toward_copy, direction_search_share
    from meshret.procedural.bodies import make_character

    offsets = make_character("average", seed=0).skeleton.offsets[None]
    T = 6
    R_copy = _random_rotations(1, T, 22, scale=0.3, seed=5)
    q_copy = matrix_to_6d(R_copy)
    R_swung = R_copy.clone()
    turn = roma.rotvec_to_rotmat(torch.linspace(0.4, 1.6, T)[:, None] * torch.tensor([0.0, 0.0, 1.0]))
    R_swung[0, :, JOINT_INDEX["LeftArm"]] = turn @ R_copy[0, :, JOINT_INDEX["LeftArm"]]
    q = matrix_to_6d(R_swung)

    def joints(x):
        _, p = forward_kinematics(rotation_6d_to_matrix(x), torch.zeros(1, T, 3), offsets[:, None], CANONICAL_PARENTS)
        return p

    def score(x):
        return hand_direction_cosine_per_frame(joints(q_copy), joints(x))[0]

    assert torch.allclose(score(q_copy), torch.ones(T), atol=1e-5)
    order = sorted(((a, b) for a in range(5) for b in range(5)), key=lambda ab: (ab[0] + ab[1], max(ab)))
    for tol in (0.01, 0.05):
        share = direction_search_share(q, q_copy, offsets, offsets, tol, 4)
        for t in range(T):
            expected = next(((a / 4, b / 4) for a, b in order if float(score(arms_toward_copy(
                q, q_copy, torch.tensor([a / 4, b / 4]).expand(1, T, 2)))[t]) >= 1.0 - tol - 1e-6), (1.0, 1.0))
            assert tuple(share[0, t].tolist()) == expected, (t, share[0, t], expected)
        assert (share[..., 0] > 0).any() and torch.equal(share[..., 1], torch.zeros(1, T))
    assert torch.equal(direction_search_share(q_copy, q_copy, offsets, offsets, 0.0, 4), torch.zeros(1, T, 2))


def test_place_arms_with_direction_search_turns_the_swung_arm_back_as_far_as_the_search_says():
    """Through :func:`place_arms` (the stage's own moves off): an incoming left arm swung into the torso
    against the source's and Copy's T-pose goes back towards Copy's by the searched shares, and its hands
    then point as Copy's do (the metric's cosine within the tolerance), which the incoming ones did not."""
    from meshret.metrics.posture import hand_direction_cosine_per_frame
    from meshret.nets.arm_placement import arms_toward_copy, direction_search_share
    from meshret.sensors import as_layout

    src, tgt, target, q_sunk, q_copy, root, posed, smp = _sunk_arm_scene()
    still = dict(contact=False, passes=1, max_push=1e-9, stride=1, sigma=0.0)
    out = place_arms(q_sunk, root, src, tgt, posed, as_layout("paper"), None,
                     PlacementOptions(**still, direction_search=0.02), q_copy=q_copy)
    share = direction_search_share(q_sunk, q_copy, src["offsets"], tgt["offsets"], 0.02, 4)
    assert (share[..., 0] > 0).all() and torch.equal(share[..., 1], torch.zeros_like(share[..., 1]))
    assert torch.allclose(rotation_6d_to_matrix(out), rotation_6d_to_matrix(arms_toward_copy(q_sunk, q_copy, share)),
                          atol=1e-5)
    from meshret.nets.arm_placement import arms_toward_copy_continuous  # the option's path, the same shares

    smooth = place_arms(q_sunk, root, src, tgt, posed, as_layout("paper"), None,
                        PlacementOptions(**still, direction_search=0.02, continuous_blend=True), q_copy=q_copy)
    assert torch.allclose(rotation_6d_to_matrix(smooth),
                          rotation_6d_to_matrix(arms_toward_copy_continuous(q_sunk, q_copy, share)), atol=1e-5)
    from meshret.nets.arm_placement import arms_toward_copy_positions  # scored and applied on the wrists' line

    lined = place_arms(q_sunk, root, src, tgt, posed, as_layout("paper"), None,
                       PlacementOptions(**still, direction_search=0.02, continuous_blend=True, position_blend=True,
                                        swivel_sigma=4.0), q_copy=q_copy)
    share_p = direction_search_share(q_sunk, q_copy, src["offsets"], tgt["offsets"], 0.02, 4, positions=True)
    assert (share_p[..., 0] > 0).all()
    want = arms_toward_copy_positions(q_sunk, q_copy, share_p, tgt["offsets"], 4.0)
    # Copy's straight T-pose arms sit at the two-bone solve's reach clamp, which turns the stage's 6D
    # round trip (1e-7) into a few 1e-3: compared at that tolerance (a wrong share moves them by 0.1 or more)
    assert torch.allclose(rotation_6d_to_matrix(lined), rotation_6d_to_matrix(want), atol=1e-2)
    assert not torch.allclose(rotation_6d_to_matrix(lined), rotation_6d_to_matrix(smooth), atol=1e-2)

    def joints(q, offsets):
        return forward_kinematics(rotation_6d_to_matrix(q), root, offsets[:, None], CANONICAL_PARENTS)[1]

    source = joints(q_copy, src["offsets"])
    copy, before, after = (hand_direction_cosine_per_frame(source, joints(q, tgt["offsets"]))
                           for q in (q_copy, q_sunk, out))
    assert (before < copy - 0.02).all() and (after >= copy - 0.02 - 1e-5).all(), (copy, before, after)


def test_direction_search_spares_a_hand_held_on_a_contact(tiny_library):
    """A generated hand-on-chest clip on another generated body: at tolerance 0 the direction search alone
    takes the held hand back to Copy's place (the contact lost again); with ``direction_spares_contacts``
    the hand keeps the place the contact transfer gave it (contact error within 10 % of the placement's),
    and with a share of 0.5 it keeps it part of the way (an error between the two)."""
    from meshret.evaluate import MetricGeometry, pair_rows
    from meshret.retarget import Retargeter

    motion, source, target = _hand_on_chest_pair(tiny_library)
    copy = Retargeter.copy()
    out = {"placed": copy.retarget(motion, source, target, place_arms=True),
           "search": copy.retarget(motion, source, target, place_arms={"direction_search": 0.0}),
           "spared": copy.retarget(motion, source, target,
                                   place_arms={"direction_search": 0.0, "direction_spares_contacts": True}),
           "half": copy.retarget(motion, source, target,
                                 place_arms={"direction_search": 0.0, "direction_spares_contacts": 0.5})}
    rows = pair_rows(motion, source, target, out, geometry=MetricGeometry("paper"), penetration_stride=10)
    err = {k: rows[k]["contact_error"]["value"] for k in out}
    assert err["search"] > 3.0 * err["placed"], err
    assert err["spared"] <= 1.1 * err["placed"] + 1e-3, err
    assert err["spared"] < err["half"] < err["search"], err  # a share spares the contact part of the way


def test_a_smoothed_swivel_stops_the_elbow_flipping_round_a_hint_on_the_axis():
    # a bent arm (upper arm 30 cm along x, forearm 25 cm down) whose wrist goal lies on the upper arm's line:
    # the hint (the old elbow) sits on the shoulder-goal axis, and a 0.05 cm wobble across it, one way on
    # even frames and the other on odd ones, decides which side the elbow goes
    from meshret.nets.arm_placement import smooth_swivel

    T = 24
    S = torch.zeros(1, T, 3)
    E = torch.tensor([30.0, 0.0, 0.0]).expand(1, T, 3)
    W = torch.tensor([30.0, -25.0, 0.0]).expand(1, T, 3)
    goal = torch.tensor([35.0, 0.0, 0.0]).expand(1, T, 3)
    side = torch.tensor([(-1.0) ** t for t in range(T)]).reshape(1, T, 1)
    steady = torch.tensor([0.0, -0.05, 0.0])  # the hint's mean side: where the forearm hangs
    hint = E + steady + torch.tensor([0.0, 0.0, 0.05]) * side
    E_plain, _ = two_bone(S, E, W, goal, hint)
    assert float((E_plain[0, 1:] - E_plain[0, :-1]).norm(dim=-1).min()) > 5.0  # it swings every frame
    g_pos = torch.zeros(1, T, 22, 3)  # only the shoulders (at the origin) are read
    hint2 = smooth_swivel(g_pos, goal[:, :, None].expand(1, T, 2, 3), hint[:, :, None].expand(1, T, 2, 3), 3.0)[:, :, 0]
    E_s, W_s = two_bone(S, E, W, goal, hint2)
    assert torch.allclose(W_s, goal, atol=1e-3)
    assert torch.allclose((E_s - S).norm(dim=-1), torch.full((1, T), 30.0), atol=1e-3)
    inner = slice(9, T - 9)  # away from the replicated edges of the low-pass
    assert float((E_s[0, inner][1:] - E_s[0, inner][:-1]).norm(dim=-1).max()) < 1.0
    assert float(E_s[0, inner, 1].max()) < 0.0  # towards the hint's mean side


def test_smooth_swivel_damps_a_wobbling_hint_and_keeps_a_steady_one():
    from meshret.nets.arm_placement import smooth_swivel

    T = 40
    g_pos = torch.zeros(1, T, 22, 3)  # both shoulders at the origin
    goal = torch.tensor([35.0, 0.0, 0.0]).expand(1, T, 2, 3)
    steady = torch.tensor([20.0, 5.0, 3.0]).expand(1, T, 2, 3)
    out = smooth_swivel(g_pos, goal, steady, 3.0)
    assert torch.allclose(out[..., 1:], steady[..., 1:], atol=1e-5)  # the part across x is kept
    wobble = steady + torch.tensor([0.0, 0.0, 1.0]) * torch.tensor([(-1.0) ** t for t in range(T)]).reshape(1, T, 1, 1) * 4
    smoothed = smooth_swivel(g_pos, goal, wobble, 3.0)
    assert float((smoothed[..., 2] - 3.0).abs()[:, 5:-5].max()) < 0.05 * 4


@pytest.mark.parametrize("bad", [{"swivel_sigma": -1.0}])
def test_swivel_sigma_must_be_frames(bad):
    from meshret.errors import ConfigError

    with pytest.raises(ConfigError, match="swivel_sigma: expected frames"):
        PlacementOptions(**bad)


def test_continuous_blend_turns_half_way_past_180_degrees_without_a_swap():
    """Each arm joint of q_copy is q's turned about a fixed axis by an angle that sweeps 160° -> 200° over
    the clip (the same rotation as -160° past the middle). Half-way the continuous blend is q's turned by
    half the angle, 80° -> 100° (truth: roma's axis-angle), so it moves 1° a frame; the 6D lerp and the
    shortest-arc slerp turn it -80° after the crossing: a jump of ~180°. Shares 0 and 1 give q's and
    q_copy's rotations; the other joints are q's."""
    import math

    import roma

    from meshret.nets.arm_placement import ARM_CHAIN, SIDES, arms_toward_copy, arms_toward_copy_continuous

    T = 41
    R = _random_rotations(1, 1, 22, seed=5).expand(1, T, 22, 3, 3)  # the same pose on every frame
    axis = torch.nn.functional.normalize(torch.tensor([0.3, -0.5, 0.8]), dim=0)
    angle = torch.deg2rad(torch.linspace(160.0, 200.0, T))  # (T,)
    turn = roma.rotvec_to_rotmat(angle[:, None] * axis)  # (T, 3, 3)
    R_copy = R @ turn[None, :, None]
    q, q_copy = matrix_to_6d(R), matrix_to_6d(R_copy)
    arm = [JOINT_INDEX[f"{s}{n}"] for s in SIDES for n in ARM_CHAIN]
    rest = [j for j in range(22) if j not in arm]

    half = rotation_6d_to_matrix(arms_toward_copy_continuous(q, q_copy, torch.full((1, T, 2), 0.5)))
    truth = R @ roma.rotvec_to_rotmat(0.5 * angle[:, None] * axis)[None, :, None]
    assert torch.allclose(half[:, :, arm], truth[:, :, arm], atol=1e-4)
    assert torch.allclose(half[:, :, rest], R[:, :, rest], atol=1e-6)
    step = roma.rotmat_geodesic_distance(half[0, 1:, arm], half[0, :-1, arm])  # (T - 1, 8) rad
    assert float(step.max()) < math.radians(1.5)
    lerp = rotation_6d_to_matrix(arms_toward_copy(q, q_copy, torch.full((1, T, 2), 0.5)))
    assert float(roma.rotmat_geodesic_distance(lerp[0, 1:, arm], lerp[0, :-1, arm]).max()) > math.radians(90)

    for share, end in ((0.0, R), (1.0, R_copy)):
        out = rotation_6d_to_matrix(arms_toward_copy_continuous(q, q_copy, torch.full((1, T, 2), share)))
        assert torch.allclose(out[:, :, arm], end[:, :, arm], atol=1e-4)


def test_continuous_blend_goes_back_to_the_shorter_way_where_the_arm_is_not_moved_or_too_far_round():
    """The relative angle sweeps about a fixed axis. 160° -> 205°, moved half-way all along: the path stays
    continuous and goes on round (half of 205° is 102.5°); with the share 0 on the middle third it starts
    again on the shorter way (205° is -155°: half-way -77.5°). 160° -> 300°: past 180° + LONG_WAY_DEG it
    goes back to the shorter way (300° is -60°: half-way -30°)."""
    import roma

    from meshret.nets.arm_placement import ARM_CHAIN, SIDES, arms_toward_copy_continuous

    T = 30
    R = _random_rotations(1, 1, 22, seed=6).expand(1, T, 22, 3, 3)
    axis = torch.nn.functional.normalize(torch.tensor([-0.2, 0.9, 0.4]), dim=0)
    arm = [JOINT_INDEX[f"{s}{n}"] for s in SIDES for n in ARM_CHAIN]

    def last_half_way(end_deg, share):
        angle = torch.deg2rad(torch.linspace(160.0, end_deg, T))
        q, q_copy = matrix_to_6d(R), matrix_to_6d(R @ roma.rotvec_to_rotmat(angle[:, None] * axis)[None, :, None])
        return rotation_6d_to_matrix(arms_toward_copy_continuous(q, q_copy, share))[0, -1, arm]

    def turned(deg):
        return R[0, -1, arm] @ roma.rotvec_to_rotmat(torch.deg2rad(torch.tensor(deg)) * axis)

    on = torch.full((1, T, 2), 0.5)
    assert torch.allclose(last_half_way(205.0, on), turned(102.5), atol=1e-4)
    paused = on.clone()
    paused[:, 10:20] = 0.0
    assert torch.allclose(last_half_way(205.0, paused), turned(-77.5), atol=1e-4)
    assert torch.allclose(last_half_way(300.0, on), turned(-30.0), atol=1e-4)


def test_position_blend_keeps_the_hands_on_the_line_where_the_rotation_path_goes_back_the_short_way():
    """Each arm joint of q_copy is q's turned about a fixed axis by 160° -> 300° over the clip: past
    180° + LONG_WAY_DEG the continuous rotation path goes back to the shorter way, and half-way its wrist
    jumps between frames. The position blend puts each wrist half-way along the straight line from q's
    wrist to Copy's, measured from the shoulder (truth: forward kinematics of the two poses), so it moves
    no more in a frame than the two ends do (the elbow keeps the rotation path's swivel, low-passed or
    not); shares 0 and 1 give q's and q_copy's arm rotations, on q's trunk (with the swivel low-passed,
    share 1 gives Copy's wrists)."""
    import roma

    from meshret.nets.arm_placement import (ARM_CHAIN, SIDES, arms_toward_copy_continuous,
                                            arms_toward_copy_positions, root_free_pose)

    T = 40
    R = _random_rotations(1, 1, 22, seed=7).expand(1, T, 22, 3, 3)
    axis = torch.nn.functional.normalize(torch.tensor([0.4, 0.7, -0.3]), dim=0)
    angle = torch.deg2rad(torch.linspace(160.0, 300.0, T))
    arm = [JOINT_INDEX[f"{s}{n}"] for s in SIDES for n in ARM_CHAIN]
    R_copy = R @ roma.rotvec_to_rotmat(torch.tensor([0.0, 0.6, 0.0]))  # another trunk: not read
    R_copy[:, :, arm] = R[:, :, arm] @ roma.rotvec_to_rotmat(angle[:, None] * axis)[None, :, None]
    q, q_copy = matrix_to_6d(R), matrix_to_6d(R_copy)
    q_arms = q.clone()  # Copy's arms on q's trunk: where a share of 1 goes
    q_arms[:, :, arm] = q_copy[:, :, arm]
    offsets = torch.tensor([[0.0, 10.0, 0.0]]).expand(1, 22, 3).clone()
    for side, x in (("Left", 1.0), ("Right", -1.0)):
        for name, length in (("Shoulder", 8.0), ("Arm", 12.0), ("ForeArm", 28.0), ("Hand", 25.0)):
            offsets[0, JOINT_INDEX[f"{side}{name}"]] = torch.tensor([x * length, 0.0, 0.0])
    half = torch.full((1, T, 2), 0.5)

    def wrists(q6):
        p = root_free_pose(q6, offsets)[1]
        return torch.stack([p[:, :, JOINT_INDEX[f"{s}Hand"]] - p[:, :, JOINT_INDEX[f"{s}Arm"]] for s in SIDES], 2)

    w0, w1 = wrists(q), wrists(q_arms)
    ends = float(torch.maximum((w0[:, 1:] - w0[:, :-1]).norm(dim=-1).max(), (w1[:, 1:] - w1[:, :-1]).norm(dim=-1).max()))
    out = arms_toward_copy_positions(q, q_copy, half, offsets)
    assert torch.allclose(wrists(out), 0.5 * (w0 + w1), atol=1e-3)
    assert float((wrists(out)[:, 1:] - wrists(out)[:, :-1]).norm(dim=-1).max()) <= ends + 1e-3
    rot = wrists(arms_toward_copy_continuous(q, q_copy, half))
    assert float((rot[:, 1:] - rot[:, :-1]).norm(dim=-1).max()) > 3 * ends  # the swap this removes
    for share, end, swivel in ((0.0, q, None), (1.0, q_arms, None), (0.0, q, 4.0)):  # the low-passed swivel
        got = arms_toward_copy_positions(q, q_copy, torch.full((1, T, 2), share), offsets, swivel)  # fades out
        assert torch.allclose(rotation_6d_to_matrix(got)[:, :, arm], rotation_6d_to_matrix(end)[:, :, arm],
                              atol=1e-4)  # where the arm is not moved
    at_copy = arms_toward_copy_positions(q, q_copy, torch.ones(1, T, 2), offsets, 4.0)  # Copy's wrists, its
    assert torch.allclose(wrists(at_copy), w1, atol=1e-3)  # elbows' swivel low-passed
    smoothed = arms_toward_copy_positions(q, q_copy, half, offsets, 4.0)  # the wrists stay on the line
    assert torch.allclose(wrists(smoothed), 0.5 * (w0 + w1), atol=1e-3)


def test_share_sigma_holds_a_brief_peak_and_turns_a_step_slower():
    """:func:`share_over_clip`: without ``share_sigma`` the shares are low-passed with ``sigma`` alone; with
    it a one-frame share of 1 is held (≥ 0.9 on its frame, where σ = 2 alone leaves 0.2) and a step's
    largest second difference (the arm's acceleration between two poses) is under a quarter of σ = 2's.
    :func:`hold_max` against a loop over the window."""
    from meshret.errors import ConfigError
    from meshret.nets.arm_placement import hold_max, share_over_clip

    T = 90
    share = torch.zeros(1, T, 2)
    share[0, 40, 0] = 1.0  # a brief peak on the left
    share[0, 45:, 1] = 1.0  # a step on the right
    idx = torch.arange(T)
    plain = share_over_clip(share, idx, T, PlacementOptions(sigma=2.0))
    assert torch.equal(plain, gaussian_smooth(share, 2.0))
    held = share_over_clip(share, idx, T, PlacementOptions(sigma=2.0, share_sigma=6.0))
    assert float(plain[0, 40, 0]) < 0.25 and float(held[0, 40, 0]) >= 0.9

    def accel(x):
        return float((x[0, 2:, 1] - 2 * x[0, 1:-1, 1] + x[0, :-2, 1]).abs().max())

    assert accel(held) < 0.25 * accel(plain)
    x = torch.rand(2, 30, 3)
    loop = torch.stack([x[:, max(0, t - 3):t + 4].amax(1) for t in range(30)], 1)
    assert torch.equal(hold_max(x, 3), loop)
    with pytest.raises(ConfigError, match="share_sigma"):
        PlacementOptions(share_sigma=-1.0)


def test_smooth_swivel_angle_swings_a_swapped_elbow_round_at_its_full_offset():
    """A hint 10 cm off the shoulder → goal axis whose direction jumps by 170° about it at frame 20: the
    angle low-pass turns it round over a few frames at 10 cm from the axis on every frame (no step over
    60°), where :func:`smooth_swivel`'s mean of the two directions passes within 2 cm of the axis; a
    steady hint is left as it is; the part along the axis is kept."""
    import math

    from meshret.nets.arm_placement import smooth_swivel, smooth_swivel_angle

    T = 41
    g_pos = torch.zeros(1, T, 22, 3)
    goal = torch.tensor([0.0, -50.0, 0.0]).expand(1, T, 2, 3).clone()  # the axis: straight down
    phi = torch.where(torch.arange(T) < 20, 0.0, math.radians(170.0))
    hint = torch.stack([10 * torch.cos(phi), torch.full((T,), -20.0), 10 * torch.sin(phi)], -1)
    hint = hint[None, :, None].expand(1, T, 2, 3).clone()
    out = smooth_swivel_angle(g_pos, goal, hint, 3.0)
    across = out[..., [0, 2]]
    assert torch.allclose(across.norm(dim=-1), torch.full((1, T, 2), 10.0), atol=1e-3)
    assert torch.allclose(out[..., 1], hint[..., 1], atol=1e-4)
    ang = torch.atan2(across[..., 1], across[..., 0])
    step = torch.rad2deg((ang[:, 1:] - ang[:, :-1] + math.pi) % (2 * math.pi) - math.pi).abs()
    assert float(step.max()) < 60.0 and abs(float(torch.rad2deg(ang[0, -1, 0])) - 170.0) < 1.0
    mean = smooth_swivel(g_pos, goal, hint, 3.0)[..., [0, 2]].norm(dim=-1)
    assert float(mean.min()) < 2.0
    steady = hint[:, :1].expand(1, T, 2, 3)
    assert torch.allclose(smooth_swivel_angle(g_pos, goal, steady, 3.0), steady, atol=1e-4)


def test_continuous_blend_without_the_long_way_limit_goes_on_round():
    """``long_way_deg=None``: 160° -> 300° moved half-way all along, the path never goes back to the shorter
    way (half of 300° is 150°), where the default goes back past 210° (half-way -30°)."""
    import roma

    from meshret.nets.arm_placement import ARM_CHAIN, SIDES, arms_toward_copy_continuous

    T = 30
    R = _random_rotations(1, 1, 22, seed=6).expand(1, T, 22, 3, 3)
    axis = torch.nn.functional.normalize(torch.tensor([-0.2, 0.9, 0.4]), dim=0)
    arm = [JOINT_INDEX[f"{s}{n}"] for s in SIDES for n in ARM_CHAIN]
    angle = torch.deg2rad(torch.linspace(160.0, 300.0, T))
    q, q_copy = matrix_to_6d(R), matrix_to_6d(R @ roma.rotvec_to_rotmat(angle[:, None] * axis)[None, :, None])
    half = torch.full((1, T, 2), 0.5)
    for limit, deg in ((None, 150.0), (30.0, -30.0)):
        last = rotation_6d_to_matrix(arms_toward_copy_continuous(q, q_copy, half, limit))[0, -1, arm]
        want = R[0, -1, arm] @ roma.rotvec_to_rotmat(torch.deg2rad(torch.tensor(deg)) * axis)
        assert torch.allclose(last, want, atol=1e-4)

