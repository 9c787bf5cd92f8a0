import math

import pytest
import roma
import torch

from meshret.errors import InvalidValueError, MeshretError
from meshret.motion import Motion
from meshret.rotations import matrix_to_6d, rotation_6d_to_matrix


def test_6d_round_trip():
    R = roma.random_rotmat((7, 22))
    assert torch.allclose(rotation_6d_to_matrix(matrix_to_6d(R)), R, atol=1e-5)


def test_quaternions_match_matrices():
    R = roma.random_rotmat((3, 22))
    m = Motion(torch.zeros(3, 3), R)
    assert torch.allclose(roma.unitquat_to_rotmat(m.quaternions()), R, atol=1e-5)


def test_resample_60_to_30_keeps_duration_and_values():
    T = 61
    angles = torch.linspace(0, math.pi / 2, T)
    R = roma.rotvec_to_rotmat(torch.stack([torch.zeros(T), angles, torch.zeros(T)], -1))[:, None].repeat(1, 22, 1, 1)
    root = torch.stack([angles, torch.zeros(T), torch.zeros(T)], -1)
    m = Motion(root, R, fps=60)
    r = m.resample(30)
    assert r.num_frames == 31 and r.fps == 30
    assert torch.allclose(r.matrices(), R[::2], atol=1e-5)
    assert torch.allclose(r.root, root[::2], atol=1e-5)


def test_nan_rotations_are_rejected():
    rot = torch.zeros(5, 22, 6)
    rot[..., 0] = 1
    rot[..., 4] = 1
    rot[3, 4, 2] = float("nan")
    with pytest.raises(InvalidValueError, match="frame 3") as err:
        Motion(torch.zeros(5, 3), rot, source="clip.bvh")
    assert "clip.bvh" in str(err.value) and isinstance(err.value, MeshretError)
