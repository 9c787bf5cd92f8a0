"""Test-time refinement: the spline correction, the sliced source field, convergence, the options, the terms."""

from __future__ import annotations

import pytest
import torch

import meshret
from meshret.refine import slice_field, slice_selection, spline_basis
from tests.conftest import shared_path


def test_spline_basis_is_a_smooth_partition_of_unity():
    B = spline_basis(61, 5)
    assert B.shape == (61, 13)
    assert torch.allclose(B.sum(1), torch.ones(61), atol=1e-6)
    assert (B >= 0).all()
    # a random correction: its second difference is small and even (no spikes at the knots), unlike
    # linear interpolation of the same knot values
    torch.manual_seed(0)
    knots = torch.randn(13)
    curve = B @ knots
    acc = (curve[2:] - 2 * curve[1:-1] + curve[:-2]).abs()
    u = torch.arange(61) * 12 / 60
    lin = torch.lerp(knots[u.floor().long().clamp(max=11)], knots[u.floor().long().clamp(max=11) + 1],
                     u - u.floor().clamp(max=11))
    acc_lin = (lin[2:] - 2 * lin[1:-1] + lin[:-2]).abs()
    assert acc.max() < 0.5 * acc_lin.max()


def test_sliced_source_field_equals_the_windows_own():
    from meshret.registry import FIELDS
    from meshret.sensors import extract_sensors, pose_sensors
    from meshret.skeleton import CANONICAL_PARENTS

    ch = meshret.load_character(shared_path("mixamo", "characters", "Mousey.npz"))
    m = meshret.load_motion(shared_path("mixamo", "motions", "Mousey", "Angry.bvh")).resample(30).slice(0, 12)
    S = extract_sensors(ch)
    posed = pose_sensors(S.as_tensor()[None], S.weights[None], m.matrices()[None], m.root[None],
                         ch.skeleton.offsets[None], CANONICAL_PARENTS)
    f = FIELDS.get("dmi")(L=8)
    valid, h = S.valid[None], torch.tensor([ch.height])
    sel = f.select(posed, valid, S.part)
    whole = f.compute(posed, sel, valid, valid, S.coords, height=h)
    sl = slice(4, 9)
    own_sel = f.select(posed[:, sl], valid, S.part)
    own = f.compute(posed[:, sl], own_sel, valid, valid, S.coords, height=h)
    cut_sel, cut = slice_selection(sel, sl), slice_field(whole, sl)
    for name in own:
        assert torch.equal(cut_sel.groups[name].targets, own_sel.groups[name].targets)
        assert torch.allclose(cut[name].values, own[name].values, atol=1e-5)
        assert torch.equal(cut[name].validity, own[name].validity)


def test_retarget_refine_flag_alone_means_the_default_steps():
    from meshret.cli.main import build_parser
    from meshret.cli.retarget import DEFAULT_REFINE_STEPS

    base = ["retarget", "--ckpt", "none", "--motion", "a.bvh", "--target", "b.npz", "--out", "c.bvh"]
    parser = build_parser()
    assert parser.parse_args(base + ["--refine"]).refine == DEFAULT_REFINE_STEPS
    assert parser.parse_args(base + ["--refine", "3"]).refine == 3
    assert parser.parse_args(base).refine is None


def test_refinement_moves_the_arms_and_keeps_the_hips_and_legs():
    """The hips and legs keep the starting motion exactly (free, the facing random-walks: nothing but
    ``rec`` sees it); the arms move; the torso stays within the posture bar of Copy."""
    from meshret.metrics.posture import torso_deviation
    from meshret.refine import LEGS, ROOT
    from meshret.retarget import Retargeter
    from meshret.skeleton import JOINT_INDEX

    src = meshret.load_character(shared_path("mixamo", "characters", "Mousey.npz"))
    tgt = meshret.load_character(shared_path("mixamo", "characters", "Peasant_Man.npz"))
    m = meshret.load_motion(shared_path("mixamo", "motions", "Mousey", "Angry.bvh")).resample(30).slice(100, 130)
    copy = Retargeter.copy().retarget(m, src, tgt)
    report: dict = {}
    refined = Retargeter.copy().retarget(m, src, tgt, refine=8, refine_options={"min_steps": 8, "report": report})
    kept = [JOINT_INDEX[n] for n in ROOT + LEGS]
    limbs = [JOINT_INDEX[n] for n in ("LeftArm", "RightArm", "LeftForeArm", "RightForeArm")]
    assert torch.allclose(refined.rotations[:, kept], copy.rotations[:, kept], atol=1e-5)
    assert (refined.rotations[:, limbs] - copy.rotations[:, limbs]).abs().max() > 1e-3
    assert report["steps"] == 8 and not report["converged"]
    assert report["after"]["penetration"] < report["before"]["penetration"]  # Copy: 49 % of Angry inside
    from meshret.kinematics import forward_kinematics
    from meshret.skeleton import CANONICAL_PARENTS

    g = [forward_kinematics(x.matrices(), x.root, tgt.skeleton.offsets, CANONICAL_PARENTS)[0] for x in (refined, copy)]
    assert torso_deviation(*g).max() < 10.0


def test_convergence_stops_on_a_plateau_not_before_min_steps():
    from meshret.refine import RefineOptions, converged

    o = RefineOptions(max_steps=100, min_steps=10, patience=4, tol=0.01)
    falling = [100.0 * 0.9 ** k for k in range(30)]
    assert not converged(falling[:9], o)  # below min_steps
    assert not converged(falling, o)  # 10 % a step: still falling
    flat = falling[:12] + [falling[11]] * 8
    assert converged(flat, o)
    assert converged([1.0] * 100, o) and converged(falling + [0.0] * 70, o)  # max_steps


def test_a_missed_goal_keeps_the_loop_going_until_max_steps():
    """A flat loss is not convergence while an adaptive goal or guard is missed on the step."""
    from meshret.refine import RefineOptions, converged

    o = RefineOptions(max_steps=100, min_steps=10, patience=4, tol=0.01)
    flat = [1.0] * 20
    assert converged(flat, o) and not converged(flat, o, goals_missed=True)
    assert converged([1.0] * 100, o, goals_missed=True)  # max_steps still ends it


def test_adapt_gains_raise_missed_goals_and_guards_and_relax_met_ones():
    """Goals (inside, contact) are missed above their factor times the start's figure, the smooth guard
    above ``smooth_guard`` times the start's acceleration, the hand-keep guard while the mean cosine
    is below Copy's less the margin; a miss multiplies the gain by ``adapt_rate``, a met goal divides it by
    the rate's square root, within [1, ``adapt_max``]."""
    from meshret.refine import RefineOptions
    from meshret.refine.loop import ADAPTIVE, adapt_gains

    o = RefineOptions(adapt_rate=2.0, adapt_max=4.0, inside_goal=0.2, contact_goal=0.8, smooth_guard=1.02)
    ref = {"inside_share": torch.tensor(0.5), "contact": torch.tensor(10.0), "smooth": torch.tensor(1.0)}
    gain = {k: 1.0 for k in ADAPTIVE}
    step = {"inside_share": torch.tensor(0.11), "contact": torch.tensor(8.1), "smooth": torch.tensor(1.03),
            "hand_cos_deficit": torch.tensor(0.002)}
    missed = adapt_gains(gain, step, ref, o)
    assert missed == {"inside": True, "contact": True, "smooth": True, "hand_keep": True}
    assert gain == {k: 2.0 for k in ADAPTIVE}
    adapt_gains(gain, step, ref, o)
    adapt_gains(gain, step, ref, o)
    assert gain == {k: 4.0 for k in ADAPTIVE}  # capped at adapt_max
    met = {"inside_share": torch.tensor(0.09), "contact": torch.tensor(7.9), "smooth": torch.tensor(1.01),
           "hand_cos_deficit": torch.tensor(-0.001)}
    missed = adapt_gains(gain, met, ref, o)
    assert not any(missed.values()) and gain == pytest.approx({k: 4.0 / 2 ** 0.5 for k in ADAPTIVE})
    for _ in range(10):
        adapt_gains(gain, met, ref, o)
    assert gain == {k: 1.0 for k in ADAPTIVE}  # never below the base weight
    gain = {k: 1.0 for k in ADAPTIVE}
    assert set(adapt_gains(gain, {"contact": torch.tensor(9.0)}, ref, o)) == {"contact"}  # absent figures skipped


def test_unknown_refine_option_is_refused():
    from meshret.refine import refine_motion

    with pytest.raises(TypeError, match="unknown option"):
        refine_motion(None, torch.zeros(3, 22, 6), torch.zeros(3, 3), None, None, bogus=1)


def test_per_frame_kept_contacts_add_up_to_the_metric():
    """The per-frame contact counts the refinement steers by are the kept-contact metric's, frame by frame."""
    from meshret.metrics.contact import kept_contact_share, kept_contacts_per_frame

    g = torch.Generator().manual_seed(3)
    T, S = 7, 30
    src = torch.randn(T, S, 3, generator=g) * 3.0
    tgt = src * 1.2 + torch.randn(T, S, 3, generator=g) * 0.6
    hands = torch.zeros(S, dtype=torch.bool)
    hands[:6] = True
    valid = torch.rand(S, generator=g) > 0.1
    kept, pairs = kept_contacts_per_frame(src, tgt, hands.nonzero()[:, 0], (~hands).nonzero()[:, 0], valid, valid,
                                          2.0, 2.4)
    share, n = kept_contact_share(src, tgt, hands.nonzero()[:, 0], (~hands).nonzero()[:, 0], valid, valid, 2.0, 2.4)
    assert int(pairs.sum()) == n > 0
    assert float(kept.sum() / pairs.sum()) == pytest.approx(float(share))
    for t in (0, T - 1):  # one frame alone is the metric on that frame
        s_t, n_t = kept_contact_share(src[t:t + 1], tgt[t:t + 1], hands.nonzero()[:, 0], (~hands).nonzero()[:, 0],
                                      valid, valid, 2.0, 2.4)
        assert int(pairs[t]) == n_t and (n_t == 0 or int(kept[t]) == round(float(s_t) * n_t))


def test_contact_term_huber_caps_the_pull_of_far_pairs():
    """Below ``huber`` radii the term is the squared excess; beyond, it grows linearly (its gradient is
    capped at 2 h); a pair already kept adds nothing and no gradient is NaN."""
    from meshret.refine import contact_term

    hands = torch.tensor([True, False, False])
    body = ~hands
    valid = torch.ones(3, dtype=torch.bool)
    src = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.5, 0.0]]])  # both body sensors in contact
    for far, h in ((0.6, 1.0), (4.0, 1.0), (4.0, 2.0)):
        tgt = torch.tensor([[[0.0, 0.0, 0.0], [1.0 + far, 0.0, 0.0], [0.0, 1.5, 0.0]]], requires_grad=True)
        plain = contact_term(src, tgt, hands, body, valid, 1.0, 1.0)
        capped = contact_term(src, tgt, hands, body, valid, 1.0, 1.0, huber=h)
        assert float(plain.detach()) == pytest.approx(far ** 2 / 2)  # one of the two pairs drifted by ``far``
        expected = far ** 2 if far < h else 2 * h * far - h ** 2
        assert float(capped.detach()) == pytest.approx(expected / 2)
        capped.backward()
        assert torch.isfinite(tgt.grad).all()
        assert float(tgt.grad[0, 1, 0]) == pytest.approx(min(2 * far, 2 * h) / 2)


def test_adaptive_gains_rise_while_the_arms_are_inside_and_hand_directions_keep_copys():
    """On a deeply penetrating pair (Angry → Peasant_Man, 49 % of the arm inside) the push-out's gain
    rises above 1 while its goal is missed; the hand-direction cosine ends at or above Copy's − 0.01
    (the ``hand_keep`` floor) and the hips and spine keep Copy's orientation exactly (fixed joints)."""
    from meshret.refine import refine_motion
    from meshret.retarget import Retargeter

    src = meshret.load_character(shared_path("mixamo", "characters", "Mousey.npz"))
    tgt = meshret.load_character(shared_path("mixamo", "characters", "Peasant_Man.npz"))
    m = meshret.load_motion(shared_path("mixamo", "motions", "Mousey", "Angry.bvh")).resample(30).slice(100, 160)
    copy = Retargeter.copy().retarget(m, src, tgt)
    report: dict = {}
    refine_motion(m, copy.rotations, copy.root, src, tgt, steps=12, min_steps=12, report=report)
    assert report["gains"]["inside"] > 1.0
    before, after = report["before"], report["after"]
    assert after["penetration"] < 0.5 * before["penetration"]
    assert after["hand_cosine"] >= before["hand_cosine"] - 0.01
    assert after["torso_max"] < 1e-2


def test_focus_sample_picks_the_vertices_inside_most_often_and_weights_keep_the_arms_mean():
    """``focus_sample`` returns arm vertices the motion puts inside the body (the fast query), the most
    frequent first; a focused RefinePair's sample weights average 1 and weigh an even sample (which stands
    for several vertices) above a focused one, so the push-out still estimates the whole arm's share."""
    from types import SimpleNamespace

    from meshret.body_sdf import body_sdf
    from meshret.kinematics import expand_points, forward_kinematics, lbs_points, skinning_transforms
    from meshret.rotations import matrix_to_6d
    from meshret.skeleton import CANONICAL_PARENTS
    from meshret.procedural.bodies import make_character
    from meshret.refine import RefineOptions
    from meshret.refine.terms import RefinePair, arm_sample, focus_sample
    from tests.test_body_sdf import _arms_into_the_belly

    ch = make_character("average", seed=0)
    sdf = body_sdf(ch)
    R, root = _arms_into_the_belly()
    picked = focus_sample(ch, sdf, R, root, 40, every=1)
    assert 0 < len(picked) <= 40
    g_rot, g_pos = forward_kinematics(R, root, ch.skeleton.offsets, CANONICAL_PARENTS)
    A_R, A_t = skinning_transforms(g_rot, g_pos, ch.rest_joints)
    inside = sdf.query(lbs_points(expand_points(ch.vertices[picked], ch.weights[picked]), A_R, A_t), A_R, A_t) < 0
    counts = inside.sum(0)
    assert (counts > 0).all() and bool((counts[:-1] >= counts[1:]).all())
    assert focus_sample(ch, sdf, R, root, 0).numel() == 0

    pair = SimpleNamespace(target=ch, sdf=sdf, root=root, opts=RefineOptions(n_focus=40))
    pair.arm_index = arm_sample(ch, 200)  # RefinePair.focus on a bare record: only what it reads
    pair.even_index = pair.arm_index
    pair.even = torch.ones(len(pair.arm_index), dtype=torch.bool)
    RefinePair.focus(pair, matrix_to_6d(R))
    assert pair.sample_weight.mean() == pytest.approx(1.0, abs=1e-5)
    assert len(pair.arm_index) > int(pair.even.sum())
    assert pair.sample_weight[pair.even].min() > pair.sample_weight[~pair.even].max()
    n_even, n_all = int(pair.even.sum()), len(pair.arm_index)
    RefinePair.focus(pair, matrix_to_6d(R.flip(0)))  # focused again: the even sample stays the first one
    assert int(pair.even.sum()) == n_even and len(pair.arm_index) >= n_all
    assert pair.sample_weight.mean() == pytest.approx(1.0, abs=1e-5)


def test_the_refinements_adam_steps_as_torch_optim_adam():
    from meshret.refine.loop import _Adam

    g = torch.Generator().manual_seed(5)
    a = torch.randn(7, 22, 6, generator=g).requires_grad_(True)
    b = a.detach().clone().requires_grad_(True)
    mine, ref = _Adam(a, 0.05), torch.optim.Adam([b], lr=0.05)
    target = torch.randn(7, 22, 6, generator=g)
    for _ in range(25):
        for p in (a, b):
            p.grad = None
            ((p - target) ** 3).abs().sum().backward()
        mine.step()
        ref.step()
    assert torch.allclose(a, b, atol=1e-5)
