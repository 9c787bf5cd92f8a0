"""The pieces of test-time refinement: the spline correction, the window tiling, the sliced source field."""

from __future__ import annotations

import pytest
import torch

import meshret
from meshret.refine import slice_field, slice_selection, spline_basis, window_starts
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


def test_windows_cover_the_clip_evenly():
    gen = torch.Generator().manual_seed(0)
    T, F = 576, 96
    starts = window_starts(T, F, 120, gen)
    assert len(starts) == 120 and min(starts) >= 0 and max(starts) <= T - F
    visits = torch.zeros(T)
    for s in starts:
        visits[s:s + F] += 1
    assert visits.min() > 0.75 * visits.mean() and visits.max() < 2.0 * visits.mean()  # the ends: up to twice
    assert window_starts(50, 96, 3, gen) == [0, 0, 0]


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
    assert parser.parse_args(base + ["--refine"]).refine == DEFAULT_REFINE_STEPS == 400
    assert parser.parse_args(base + ["--refine", "3"]).refine == 3
    assert parser.parse_args(base).refine is None


def test_refinement_moves_the_limbs_and_keeps_the_root():
    """The root keeps Copy's rotation exactly (free, it random-walks: nothing but ``rec`` and ``ef``
    sees the facing); the arms are moved out of the body."""
    from meshret.refine import ROOT
    from meshret.retarget import Retargeter
    from meshret.skeleton import JOINT_INDEX

    src = meshret.load_character(shared_path("mixamo", "characters", "Mousey.npz"))
    tgt = meshret.load_character(shared_path("mixamo", "characters", "Peasant_Man.npz"))
    m = meshret.load_motion(shared_path("mixamo", "motions", "Mousey", "Angry.bvh")).resample(30).slice(100, 124)
    copy = Retargeter.copy().retarget(m, src, tgt)
    refined = Retargeter.copy().retarget(m, src, tgt, refine=4)
    torso = [JOINT_INDEX[n] for n in ROOT]
    limbs = [JOINT_INDEX[n] for n in ("LeftArm", "RightArm", "LeftForeArm", "RightForeArm")]
    assert torch.allclose(refined.rotations[:, torso], copy.rotations[:, torso], atol=1e-5)
    assert (refined.rotations[:, limbs] - copy.rotations[:, limbs]).abs().max() > 1e-3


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


def test_multipliers_rise_where_a_goal_is_missed_and_stay_in_range():
    from meshret.refine import update_multipliers

    lam = torch.tensor([1.0, 1.0, 3.9, 0.25])
    out = update_multipliers(lam, torch.tensor([True, False, True, False]), 1.2, 0.2, 4.0)
    assert torch.allclose(out, torch.tensor([1.2, 1 / 1.2, 4.0, 0.25 / 1.2]))
    assert update_multipliers(torch.tensor([0.2]), torch.tensor([False]), 1.2, 0.2, 4.0).item() == pytest.approx(0.2)


def test_adaptive_refinement_presses_contacts_first_then_the_push_out():
    """From Copy on a penetrating real pair: while the clip keeps Copy's share of contacts (a goal
    always met, ``contact_margin=-1``) the push-out multiplier rises and the contact one falls; while
    it does not (``contact_margin=1``, never met) the contact multiplier rises and the push-out one
    stays at 1. ``adaptive=False`` leaves both at 1."""
    from meshret.retarget import Retargeter

    src = meshret.load_character(shared_path("mixamo", "characters", "Mousey.npz"))
    tgt = meshret.load_character(shared_path("mixamo", "characters", "Peasant_Man.npz"))
    m = meshret.load_motion(shared_path("mixamo", "motions", "Mousey", "Angry.bvh")).resample(30).slice(100, 124)

    def trace(steps, **options):
        out: list = []
        Retargeter.copy().retarget(m, src, tgt, refine=steps, refine_options={"trace": out, **options})
        return out

    met = trace(4, contact_margin=-1.0)
    assert met[-1]["lam_inside"] > 1.0 and met[-1]["lam_contact"] == pytest.approx(1.2 ** -4)
    assert all(1.0 <= t["lam_inside"] <= 4.0 and 0.2 <= t["lam_contact"] <= 4.0 for t in met)
    missed = trace(4, contact_margin=1.0)
    assert all(t["lam_inside"] == 1.0 for t in missed) and missed[-1]["lam_contact"] == pytest.approx(1.2 ** 4)
    off = trace(2, adaptive=False)
    assert all(t["lam_inside"] == 1.0 and t["lam_contact"] == 1.0 for t in off)
