"""Posture metrics: hand-direction cosine and torso deviation, against hand-computed truth."""

from __future__ import annotations

import math

import pytest
import torch

from meshret.metrics.posture import hand_direction_cosine, hand_direction_cosine_per_frame, torso_deviation
from meshret.skeleton import JOINT_INDEX


def _joints(lh, rh, head) -> torch.Tensor:
    j = torch.zeros(1, 22, 3)
    j[0, JOINT_INDEX["LeftHand"]], j[0, JOINT_INDEX["RightHand"]] = torch.tensor(lh), torch.tensor(rh)
    j[0, JOINT_INDEX["Head"]] = torch.tensor(head)
    return j


def test_hand_cosine_is_one_for_a_scaled_copy_and_drops_for_a_folded_torso():
    src = _joints([10.0, 100.0, 20.0], [-10.0, 100.0, 20.0], [0.0, 150.0, 0.0])
    assert hand_direction_cosine(src, src * 1.7).item() == pytest.approx(1.0, abs=1e-6)
    # the torso folded 90 deg forward about the hips at the origin: (x, y, z) -> (x, -z, y)
    folded = src[..., [0, 2, 1]] * torch.tensor([1.0, -1.0, 1.0])
    per = hand_direction_cosine_per_frame(src, folded)
    # by hand: hand->head (-10, 50, -20) vs (-10, 20, 50): cos = (100 + 1000 - 1000) / 3000; the
    # hand-hand vector (-20, 0, 0) is unchanged: cos 1
    expected = (2 * (100.0 / 3000.0) + 1.0) / 3.0
    assert per.item() == pytest.approx(expected, abs=1e-5)


def test_torso_deviation_is_the_largest_angle_over_the_torso_joints():
    import roma

    T = 3
    copy = torch.eye(3).repeat(T, 22, 1, 1)
    out = copy.clone()
    out[1, JOINT_INDEX["Spine1"]] = roma.rotvec_to_rotmat(torch.tensor([math.radians(25.0), 0.0, 0.0]))
    out[2, JOINT_INDEX["Hips"]] = roma.rotvec_to_rotmat(torch.tensor([0.0, math.radians(7.0), 0.0]))
    out[2, JOINT_INDEX["LeftHand"]] = roma.rotvec_to_rotmat(torch.tensor([0.0, math.radians(90.0), 0.0]))  # not torso
    dev = torso_deviation(out, copy)
    assert dev.tolist() == pytest.approx([0.0, 25.0, 7.0], abs=1e-3)


def test_registered_posture_metrics_pool_over_frames_and_take_the_largest():
    """Two clips fed one after the other: the mean over all their frames, and the largest frame."""
    import roma

    from meshret.metrics.inputs import MetricInputs, build_metrics, merged

    def clip(degrees):  # Spine tilted by the given angles, one frame each; Copy upright
        out = torch.eye(3).repeat(len(degrees), 22, 1, 1)
        for t, d in enumerate(degrees):
            out[t, JOINT_INDEX["Spine"]] = roma.rotvec_to_rotmat(torch.tensor([math.radians(d), 0.0, 0.0]))
        src = _joints([10.0, 100.0, 20.0], [-10.0, 100.0, 20.0], [0.0, 150.0, 0.0]).repeat(len(degrees), 1, 1)
        return MetricInputs(joints=src[None] * 2.0, height=torch.tensor([170.0]), src_joints=src[None],
                            global_rotations=out[None], copy_global_rotations=torch.eye(3).repeat(len(degrees), 22, 1, 1)[None])

    fed = []
    for degrees in ([10.0, 30.0], [5.0, 5.0, 20.0]):
        m = build_metrics(["hand_cosine", "torso_deviation", "torso_deviation_max", "mse"])
        x = clip(degrees)
        assert not m["mse"].accepts(x)  # no ground truth: left out
        for k in ("hand_cosine", "torso_deviation", "torso_deviation_max"):
            assert m[k].accepts(x)
            m[k].feed(x)
        fed.append(m)
    pooled = {k: merged([f[k] for f in fed]) for k in ("hand_cosine", "torso_deviation", "torso_deviation_max")}
    assert float(pooled["hand_cosine"].compute()) == pytest.approx(1.0, abs=1e-6)  # a scaled copy of the hands
    assert float(pooled["torso_deviation"].compute()) == pytest.approx((10 + 30 + 5 + 5 + 20) / 5, abs=1e-3)
    assert float(pooled["torso_deviation_max"].compute()) == pytest.approx(30.0, abs=1e-3)
    assert pooled["torso_deviation"].counted() == pooled["torso_deviation_max"].counted() == 5
