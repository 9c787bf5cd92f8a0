"""TRS matrices and rigid frames of glTF nodes (numpy, float64; quaternions x, y, z, w as glTF stores them)."""

from __future__ import annotations

import numpy as np

from ...rotations import matrix_to_quaternion_np, nearest_rotation_np, quaternion_to_matrix_np


def trs_matrix(t, q, s) -> np.ndarray:
    """(..., 4, 4) from translation (..., 3), quaternion (..., 4) and scale (..., 3): T · R · S."""
    t, q, s = (np.asarray(a, dtype=np.float64) for a in (t, q, s))
    shape = np.broadcast_shapes(t.shape[:-1], q.shape[:-1], s.shape[:-1])
    M = np.zeros(shape + (4, 4))
    M[..., :3, :3] = quaternion_to_matrix_np(q) * s[..., None, :]
    M[..., :3, 3] = t
    M[..., 3, 3] = 1.0
    return M


def decompose_trs(M: np.ndarray):
    """Translation, quaternion and scale of a (4, 4) affine matrix (shear is dropped)."""
    M = np.asarray(M, dtype=np.float64)
    L = M[:3, :3]
    s = np.linalg.norm(L, axis=0)
    if np.linalg.det(L) < 0:
        s[0] = -s[0]
    R = nearest_rotation_np(L / np.where(np.abs(s) < 1e-12, 1.0, s))
    return M[:3, 3].copy(), matrix_to_quaternion_np(R), s


def rigid_cm(M: np.ndarray, unit: float) -> np.ndarray:
    """World transforms (..., 4, 4) in file units -> rigid transforms in cm (scale removed, t · unit)."""
    M = np.asarray(M, dtype=np.float64)
    out = np.zeros_like(M)
    out[..., :3, :3] = nearest_rotation_np(M[..., :3, :3])
    out[..., :3, 3] = M[..., :3, 3] * unit
    out[..., 3, 3] = 1.0
    return out
