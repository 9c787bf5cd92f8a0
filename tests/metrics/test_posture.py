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
