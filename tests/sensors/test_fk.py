"""Sensor forward kinematics: rest pose identity, per-sensor brute force, orthonormal frames, gradients.

The checks on a character run on generated bodies (no data files) and on Mousey (../shared/data).
"""

from __future__ import annotations

import pytest
import roma
import torch

from meshret.kinematics import forward_kinematics
from meshret.sensors import extract_sensors, pose_sensors
from tests.sensors.synthetic import character, cylinder_character


@pytest.fixture(scope="module", params=["generated:average", "generated:obese", "Mousey"])
def body(request):
    """A character and its paper sensors: generated bodies (always run) and Mousey (needs ../shared/data)."""
    ch = character(request.param)
    return ch, extract_sensors(ch)


def _random_pose(B, T, scale=0.6, seed=0, dtype=torch.float32):
    g = torch.Generator().manual_seed(seed)
    rot = roma.rotvec_to_rotmat(scale * torch.randn(B, T, 22, 3, generator=g, dtype=torch.float64)).to(dtype)
    root = (torch.randn(B, T, 3, generator=g, dtype=torch.float64) * 20).to(dtype)
    return rot, root


def _args(ch, s):
    return s.as_tensor(), s.weights, ch.skeleton.offsets, ch.skeleton.parents


def test_rest_pose_gives_rest_sensors(body):
    ch, s = body
    sensors, w, off, parents = _args(ch, s)
    rot = torch.eye(3).expand(2, 3, 22, 3, 3)
    root = off[0].expand(2, 3, 3)
    posed = pose_sensors(sensors, w, rot, root, off, parents)
    assert posed.shape == (2, 3, 288, 4, 3)
    assert torch.allclose(posed, sensors.expand_as(posed), atol=1e-4)
    assert posed[:, :, ~s.valid].abs().max() == 0  # invalid sensors stay zero


def test_matches_per_sensor_brute_force(body):
    ch, s = body
    sensors, w, off, parents = _args(ch, s)
    rot, root = _random_pose(2, 2, dtype=torch.float64)
    posed = pose_sensors(sensors.double(), w.double(), rot, root, off.double(), parents)
    grot, gpos = forward_kinematics(rot, root, off.double(), parents)
    rest = ch.rest_joints.double()
    for b in range(2):
        for t in range(2):
            for i in torch.nonzero(s.valid).squeeze(1)[::17].tolist():
                p = sensors[i, 0].double()
                A = torch.zeros(4, 4, dtype=torch.float64)
                for n in range(22):
                    G = torch.eye(4, dtype=torch.float64)
                    G[:3, :3] = grot[b, t, n]
                    G[:3, 3] = gpos[b, t, n] - grot[b, t, n] @ rest[n]
                    A += w[i, n].double() * G
                assert torch.allclose(posed[b, t, i, 0], A[:3, :3] @ p + A[:3, 3], atol=1e-8)
                n_ = A[:3, :3] @ sensors[i, 1].double()
                assert torch.allclose(posed[b, t, i, 1], n_ / n_.norm(), atol=1e-8)


def test_frames_stay_orthonormal_and_batched_inputs(body):
    ch, s = body
    sensors, w, off, parents = _args(ch, s)
    rot, root = _random_pose(3, 4, scale=1.0, seed=1)
    posed = pose_sensors(sensors.expand(3, -1, -1, -1), w.expand(3, -1, -1), rot, root, off.expand(3, -1, -1),
                         parents)
    f = posed[:, :, s.valid, 1:].double()
    eye = torch.eye(3, dtype=torch.float64)
    assert torch.allclose(f @ f.transpose(-1, -2), eye.expand_as(f), atol=1e-5)
    assert torch.allclose(torch.linalg.det(f), torch.ones(f.shape[:-2], dtype=torch.float64), atol=1e-5)
    assert torch.allclose(posed, pose_sensors(sensors, w, rot, root, off, parents))


def test_gradients_flow_to_rotations_and_root():
    ch = cylinder_character()
    s = extract_sensors(ch, cache=False)
    rot, root = _random_pose(2, 3, seed=2)
    rot.requires_grad_(True)
    root.requires_grad_(True)
    posed = pose_sensors(s.as_tensor(), s.weights, rot, root, ch.skeleton.offsets, ch.skeleton.parents)
    (posed[..., 0, :].pow(2).sum() + posed[..., 1:, :].sum()).backward()
    assert torch.isfinite(rot.grad).all() and rot.grad[:, :, 15].abs().sum() > 0  # the cylinder's joint
    assert rot.grad[:, :, 0].abs().sum() > 0 and root.grad.abs().sum() > 0
    assert rot.grad[:, :, 6].abs().sum() == 0  # a leg joint moves no sensor of the arm cylinder


def test_shape_errors():
    ch = cylinder_character()
    s = extract_sensors(ch, cache=False)
    with pytest.raises(ValueError, match="rotations"):
        pose_sensors(s.as_tensor(), s.weights, torch.eye(3).expand(22, 3, 3), torch.zeros(3), ch.skeleton.offsets,
                     ch.skeleton.parents)


def test_points_only_equal_the_full_result_s_points(body):
    """``frames=False`` poses the points alone: exactly row 0 of the full result."""
    ch, s = body
    sensors, w, off, parents = _args(ch, s)
    rot, root = _random_pose(2, 5, seed=3)
    full = pose_sensors(sensors, w, rot, root, off, parents)
    pts = pose_sensors(sensors, w, rot, root, off, parents, frames=False)
    assert pts.shape == (2, 5, 288, 1, 3)
    assert torch.equal(pts[..., 0, :], full[..., 0, :])
