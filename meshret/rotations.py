"""Rotation conversions, built on roma (a maintained rotation library).

The 6D representation is Zhou et al. (CVPR 2019): the first two *columns* of the rotation matrix,
stored as ``(..., 6) = [R[:,0], R[:,1]]``; it maps back through Gram-Schmidt. Quaternions are
``(x, y, z, w)`` as roma and scipy store them.
"""

from __future__ import annotations

import roma
import torch


def matrix_to_6d(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 6): the first two columns, concatenated."""
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def rotation_6d_to_matrix(x: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3) rotation matrices (Gram-Schmidt, differentiable)."""
    m = torch.stack([x[..., 0:3], x[..., 3:6]], dim=-1)  # (..., 3, 2)
    return roma.special_gramschmidt(m)


def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 4) unit quaternions (x, y, z, w)."""
    return roma.rotmat_to_unitquat(R)


def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternions (x, y, z, w) -> (..., 3, 3)."""
    return roma.unitquat_to_rotmat(q / q.norm(dim=-1, keepdim=True))


def identity_6d(*shape: int, dtype=torch.float32) -> torch.Tensor:
    """(*shape, 6) identity rotations in 6D."""
    out = torch.zeros(*shape, 6, dtype=dtype)
    out[..., 0] = 1.0
    out[..., 4] = 1.0
    return out


def slerp_matrices(R0: torch.Tensor, R1: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Spherical interpolation between rotation matrices; ``t`` broadcasts against the batch shape."""
    q0, q1 = matrix_to_quaternion(R0), matrix_to_quaternion(R1)
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    dot = dot.abs().clamp(max=1.0)
    t = t[..., None]
    theta = torch.acos(dot)
    sin = torch.sin(theta)
    small = sin < 1e-6
    w0 = torch.where(small, 1 - t, torch.sin((1 - t) * theta) / torch.where(small, torch.ones_like(sin), sin))
    w1 = torch.where(small, t, torch.sin(t * theta) / torch.where(small, torch.ones_like(sin), sin))
    return quaternion_to_matrix(w0 * q0 + w1 * q1)
