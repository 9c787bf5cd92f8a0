"""The rotation conversions of meshret.rotations are roma's code without roma's import cost, and the
Euler conversions of the BVH reader and writer are written out without scipy.spatial's: they must give
roma's and scipy's results (the independent truth here), on random and on edge-case inputs."""

import math

import itertools

import numpy as np
import pytest
import roma
import torch
from scipy.spatial.transform import Rotation

from meshret import rotations as rot


def _random_rotations(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    q = torch.randn(n, 4, generator=g, dtype=torch.float64)
    R = roma.unitquat_to_rotmat(q / q.norm(dim=-1, keepdim=True))
    # edge cases: identity, half turns about each axis (Shepperd's branch changes), a near-identity
    special = [torch.eye(3, dtype=torch.float64)]
    special += [roma.rotvec_to_rotmat(torch.tensor(v, dtype=torch.float64) * math.pi) for v in torch.eye(3).tolist()]
    special += [roma.rotvec_to_rotmat(torch.tensor([1e-8, -2e-8, 3e-9], dtype=torch.float64))]
    return torch.cat([R, torch.stack(special)])


def test_gramschmidt_matches_roma_with_batch_shapes():
    m = torch.randn(4, 5, 3, 2, generator=torch.Generator().manual_seed(1))
    assert torch.equal(rot._special_gramschmidt(m), roma.special_gramschmidt(m))
    assert torch.equal(rot.rotation_6d_to_matrix(torch.cat([m[..., 0], m[..., 1]], -1)), roma.special_gramschmidt(m))


def test_quaternion_conversions_match_roma():
    R = _random_rotations(200)
    assert torch.equal(rot._rotmat_to_unitquat(R), roma.rotmat_to_unitquat(R))
    assert torch.equal(rot.matrix_to_quaternion(R.reshape(5, 41, 3, 3)), roma.rotmat_to_unitquat(R).reshape(5, 41, 4))
    q = roma.rotmat_to_unitquat(R)
    assert torch.equal(rot._unitquat_to_rotmat(q), roma.unitquat_to_rotmat(q))
    assert torch.allclose(rot.quaternion_to_matrix(q), R, atol=1e-12)


def test_rotvec_matches_roma_including_small_angles():
    g = torch.Generator().manual_seed(2)
    rv = torch.cat([torch.randn(100, 3, generator=g), torch.randn(20, 3, generator=g) * 1e-7, torch.zeros(1, 3)])
    assert torch.equal(rot._rotvec_to_rotmat(rv), roma.rotvec_to_rotmat(rv))
    assert torch.equal(rot._rotvec_to_rotmat(rv.reshape(11, 11, 3)), roma.rotvec_to_rotmat(rv).reshape(11, 11, 3, 3))


def test_rotvec_from_matrix_matches_roma():
    g = torch.Generator().manual_seed(4)
    rv = torch.cat([torch.randn(200, 3, generator=g), torch.randn(20, 3, generator=g) * 1e-5, torch.zeros(1, 3)])
    rv = rv * (torch.rand(221, 1, generator=g) * 3.1 / rv.norm(dim=-1, keepdim=True).clamp(min=1e-12)).clamp(max=1.0)
    R = roma.rotvec_to_rotmat(rv)
    assert torch.allclose(rot.matrix_to_rotvec(R), roma.rotmat_to_rotvec(R), atol=1e-6)
    assert torch.allclose(rot.matrix_to_rotvec(R.double()), rv.double(), atol=1e-6)
    assert rot.matrix_to_rotvec(R.reshape(13, 17, 3, 3)).shape == (13, 17, 3)


def test_importing_the_retarget_path_does_not_import_roma_or_dynamo():
    """Nor the refinement's (``--refine``): its metric functions come without torchmetrics (1.5-2.4 s)."""
    import subprocess
    import sys

    code = ("import sys, meshret.retarget, meshret.inference, meshret.rotations, meshret.io.bvh, meshret.refine; "
            "print(sorted(m for m in ('roma', 'torch._dynamo', 'lightning', 'torchmetrics', 'scipy.spatial', 'trimesh') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"


@pytest.mark.parametrize("axes", ["".join(p) for p in itertools.permutations("XYZ")] + ["ZX", "Y"])
def test_euler_conversions_match_scipy(axes):
    rng = np.random.default_rng(len(axes) * 7 + ord(axes[0]))
    ang = rng.uniform(-180, 180, (500, len(axes)))
    if len(axes) == 3:
        ang[:, 1] /= 2
    R = Rotation.from_euler(axes, ang, degrees=True).as_matrix()
    np.testing.assert_allclose(rot.euler_to_matrix_np(axes, ang), R, atol=1e-14)
    full = axes + "".join(a for a in "XYZ" if a not in axes)
    ref = Rotation.from_matrix(R).as_euler(full, degrees=True)[:, : len(axes)]
    np.testing.assert_allclose(rot.matrix_to_euler_np(R, axes), ref, atol=1e-9)


@pytest.mark.parametrize("axes", ["ZXY", "XYZ", "ZYX", "YXZ"])
def test_euler_at_gimbal_lock_follows_scipy(axes):
    ang = np.array([[30.0, 90.0, 40.0], [10.0, -90.0, -20.0], [0.0, 89.99999, 5.0]])
    R = Rotation.from_euler(axes, ang, degrees=True).as_matrix()
    with pytest.warns(UserWarning):  # scipy says: gimbal lock, third angle set to zero
        ref = Rotation.from_matrix(R).as_euler(axes, degrees=True)
    got = rot.matrix_to_euler_np(R, axes)
    np.testing.assert_allclose(got, ref, atol=1e-6)
    np.testing.assert_allclose(rot.euler_to_matrix_np(axes, got), R, atol=1e-9)
