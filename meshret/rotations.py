"""Rotation conversions (roma's formulas, without importing roma).

The 6D representation is Zhou et al. (CVPR 2019): the first two *columns* of the rotation matrix,
stored as ``(..., 6) = [R[:,0], R[:,1]]``; it maps back through Gram-Schmidt. Quaternions are
``(x, y, z, w)`` as roma, scipy and glTF store them.

The torch functions serve the network and the kinematics; the ``*_np`` functions at the end are their
float64 numpy counterparts for the file readers and writers (:mod:`meshret.io`), kept here so that
rotation maths lives in one module.

Why not roma itself here: importing roma imports ``torch._dynamo`` (it wraps two autograd functions
with ``torch._dynamo.disable`` at import), about 1.8 s of every command's start on this CPU, while a
whole ``meshret retarget`` should take 3 s (issue 18). The four conversions the commands need
(:func:`_special_gramschmidt`, :func:`_rotmat_to_unitquat`, :func:`_unitquat_to_rotmat`,
:func:`_rotvec_to_rotmat`, and :func:`matrix_to_rotvec` for the jitter metric, which refinement's summary
reports) are therefore roma 1.8's own code (Copyright (c) 2020 NAVER Corp., 3-Clause BSD License),
copied with the batch flattening removed; ``tests/test_rotations_vs_libraries.py`` checks them against
roma. Modules off the commands' start path (the procedural generator, the viewer) use roma directly.
"""

from __future__ import annotations

import numpy as np
import torch


def _special_gramschmidt(M: torch.Tensor) -> torch.Tensor:
    """(..., 3, 2) -> (..., 3, 3): roma.special_gramschmidt (epsilon 0)."""
    x, y = M[..., 0], M[..., 1]
    x = x / torch.clamp_min(torch.norm(x, dim=-1, keepdim=True), 0)
    y = y - torch.sum(x * y, dim=-1, keepdim=True) * x
    y = y / torch.clamp_min(torch.norm(y, dim=-1, keepdim=True), 0)
    z = torch.cross(x, y, dim=-1)
    return torch.stack((x, y, z), dim=-1)


def _unitquat_to_rotmat(quat: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternions (x, y, z, w) -> (..., 3, 3): roma.unitquat_to_rotmat."""
    x, y, z, w = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return torch.stack((x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw),
                        2 * (xy + zw), - x2 + y2 - z2 + w2, 2 * (yz - xw),
                        2 * (xz - yw), 2 * (yz + xw), - x2 - y2 + z2 + w2), dim=-1).reshape(quat.shape[:-1] + (3, 3))


def _rotmat_to_unitquat(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 4) unit quaternions (x, y, z, w): roma.rotmat_to_unitquat (Markley 2008's
    variant of Shepperd's method: of the four candidates 4 q_i q, the one with the largest q_i^2)."""
    (a11, a12, a13), (a21, a22, a23), (a31, a32, a33) = (row.unbind(-1) for row in R.transpose(-1, -2).unbind(-2))
    x = torch.stack([1 + a11 - a22 - a33, a12 + a21, a13 + a31, a23 - a32,
                     a21 + a12, 1 + a22 - a33 - a11, a23 + a32, a31 - a13,
                     a31 + a13, a32 + a23, 1 + a33 - a11 - a22, a12 - a21,
                     a23 - a32, a31 - a13, a12 - a21, 1 + a11 + a22 + a33], dim=-1).unflatten(-1, (4, 4))
    i = x.diagonal(dim1=-2, dim2=-1).argmax(dim=-1)
    x_i = torch.gather(x, -2, i[..., None, None].expand(*i.shape, 1, 4))[..., 0, :]
    return x_i / torch.norm(x_i, dim=-1, keepdim=True)


def _rotvec_to_rotmat(rotvec: torch.Tensor, epsilon: float = 1e-6) -> torch.Tensor:
    """(..., 3) rotation vectors (rad) -> (..., 3, 3): roma.rotvec_to_rotmat (Rodrigues; first order
    below ``epsilon``)."""
    theta = torch.norm(rotvec, dim=-1)
    axis = rotvec / torch.clamp_min(theta[..., None], epsilon)
    kx, ky, kz = axis[..., 0], axis[..., 1], axis[..., 2]
    sin_theta, one_minus_cos_theta = torch.sin(theta), 1 - torch.cos(theta)
    xs, ys, zs = kx * sin_theta, ky * sin_theta, kz * sin_theta
    xyc, xzc, yzc = kx * ky * one_minus_cos_theta, kx * kz * one_minus_cos_theta, ky * kz * one_minus_cos_theta
    xxc, yyc, zzc = kx ** 2 * one_minus_cos_theta, ky ** 2 * one_minus_cos_theta, kz ** 2 * one_minus_cos_theta
    shape = rotvec.shape[:-1] + (3, 3)
    R_rodrigues = torch.stack([1 - yyc - zzc, xyc - zs, xzc + ys,
                               xyc + zs, 1 - xxc - zzc, -xs + yzc,
                               xzc - ys, xs + yzc, 1 - xxc - yyc], dim=-1).reshape(shape)
    xs, ys, zs = rotvec[..., 0], rotvec[..., 1], rotvec[..., 2]
    one = torch.ones_like(xs)
    R_first_order = torch.stack([one, -zs, ys, zs, one, -xs, -ys, xs, one], dim=-1).reshape(shape)
    return torch.where((theta < epsilon)[..., None, None], R_first_order, R_rodrigues)


def rotvec_to_matrix(rotvec: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors (rad, any angle) -> (..., 3, 3) rotations (Rodrigues, :func:`_rotvec_to_rotmat`)."""
    return _rotvec_to_rotmat(rotvec)


def matrix_to_rotvec(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations -> (..., 3) shortest-arc rotation vectors (rad): roma.rotmat_to_rotvec's formula
    (via :func:`_rotmat_to_unitquat`; ``θ / sin θ`` by its Taylor series below 1e-3 rad of half angle)."""
    q = _rotmat_to_unitquat(R)
    q = q * ((q[..., 3:] > 0).to(q.dtype) * 2.0 - 1.0)  # w > 0: the angle in [0, π]
    half = torch.atan2(torch.norm(q[..., :3], dim=-1), q[..., 3])
    small = half.abs() < 1e-3
    inv_sinc = torch.where(small, 1 + half ** 2 / 6 + 7 * half ** 4 / 360,
                           half / torch.where(small, torch.ones_like(half), torch.sin(half)))
    return (2.0 * inv_sinc)[..., None] * q[..., :3]


def matrix_to_6d(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 6): the first two columns, concatenated."""
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def rotation_6d_to_matrix(x: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3) rotation matrices (Gram-Schmidt, differentiable)."""
    m = torch.stack([x[..., 0:3], x[..., 3:6]], dim=-1)  # (..., 3, 2)
    return _special_gramschmidt(m)


def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 4) unit quaternions (x, y, z, w)."""
    return _rotmat_to_unitquat(R)


def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternions (x, y, z, w) -> (..., 3, 3)."""
    return _unitquat_to_rotmat(q / q.norm(dim=-1, keepdim=True))


def identity_6d(*shape: int, dtype=torch.float32) -> torch.Tensor:
    """(*shape, 6) identity rotations in 6D."""
    out = torch.zeros(*shape, 6, dtype=dtype)
    out[..., 0] = 1.0
    out[..., 4] = 1.0
    return out


def shortest_arc_rotation(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(N, 3, 3) rotations taking the directions a (N, 3) onto b (N, 3) by the shortest arc (identity if parallel)."""
    a = torch.nn.functional.normalize(a, dim=-1)
    b = torch.nn.functional.normalize(b, dim=-1)
    axis = torch.linalg.cross(a, b, dim=-1)
    s = axis.norm(dim=-1, keepdim=True)
    c = (a * b).sum(-1, keepdim=True)
    angle = torch.atan2(s, c)
    rv = torch.where(s > 1e-8, axis / s.clamp(min=1e-12) * angle, torch.zeros_like(axis))
    return _rotvec_to_rotmat(rv)


def slerp_matrices(R0: torch.Tensor, R1: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Spherical interpolation between rotation matrices; ``t`` broadcasts against the batch shape."""
    return quaternion_to_matrix(slerp_quaternions(matrix_to_quaternion(R0), matrix_to_quaternion(R1), t))


def slerp_quaternions(q0: torch.Tensor, q1: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternions (x, y, z, w), ``t`` (...) -> (..., 4) the spherical interpolation along the
    shorter arc (not normalised: :func:`quaternion_to_matrix` normalises)."""
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    dot = dot.abs().clamp(max=1.0)
    t = t[..., None]
    theta = torch.acos(dot)
    sin = torch.sin(theta)
    small = sin < 1e-6
    w0 = torch.where(small, 1 - t, torch.sin((1 - t) * theta) / torch.where(small, torch.ones_like(sin), sin))
    w1 = torch.where(small, t, torch.sin(t * theta) / torch.where(small, torch.ones_like(sin), sin))
    return w0 * q0 + w1 * q1


# ----------------------------------------------------------------------------------------------
# numpy (float64) helpers for the file readers and writers, which work in numpy throughout


def quaternion_to_matrix_np(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w; normalised here) -> (..., 3, 3) float64 rotation matrices.

    Written out rather than through scipy so that glTF rest and animation matrices come out bit for bit
    the same on every scipy version (the readers' tests compare files exactly).
    """
    q = np.asarray(q, dtype=np.float64)
    q = q / np.clip(np.linalg.norm(q, axis=-1, keepdims=True), 1e-12, None)
    x, y, z, w = np.moveaxis(q, -1, 0)
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quaternion_np(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) float64 unit quaternions (x, y, z, w), w >= 0 (scipy)."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=np.float64)
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat().reshape(R.shape[:-2] + (4,))
    return np.where(q[..., 3:4] < 0, -q, q)


def continuous_quaternions_np(R: np.ndarray) -> np.ndarray:
    """(T, 3, 3) -> (T, 4) quaternions (x, y, z, w) with no sign flip between consecutive frames."""
    q = matrix_to_quaternion_np(R)
    for t in range(1, len(q)):
        if np.dot(q[t], q[t - 1]) < 0:
            q[t] = -q[t]
    return q


def slerp_quaternions_np(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Shortest-path spherical interpolation of (..., 4) quaternions with (...) weights ``u`` in [0, 1]."""
    q0 = q0 / np.linalg.norm(q0, axis=-1, keepdims=True)
    q1 = q1 / np.linalg.norm(q1, axis=-1, keepdims=True)
    d = np.sum(q0 * q1, axis=-1)
    q1 = np.where(d[..., None] < 0, -q1, q1)
    d = np.abs(d)
    u = np.asarray(u, dtype=np.float64)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(theta)
    small = s < 1e-6
    s_safe = np.where(small, 1.0, s)
    a = np.where(small, 1 - u, np.sin((1 - u) * theta) / s_safe)
    b = np.where(small, u, np.sin(u * theta) / s_safe)
    q = a[..., None] * q0 + b[..., None] * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def nearest_rotation_np(L: np.ndarray) -> np.ndarray:
    """The nearest rotation (polar decomposition, by SVD) of (..., 3, 3) linear maps; det +1."""
    u, _, vt = np.linalg.svd(L)
    d = np.sign(np.linalg.det(u @ vt))
    u = u.copy()
    u[..., :, -1] *= d[..., None]
    return u @ vt


def _axis_rotations_np(axis: int, radians: np.ndarray) -> np.ndarray:
    """(N,) angles about coordinate axis 0, 1 or 2 -> (N, 3, 3) rotation matrices."""
    c, s = np.cos(radians), np.sin(radians)
    R = np.zeros(radians.shape + (3, 3))
    j, k = (axis + 1) % 3, (axis + 2) % 3
    R[..., axis, axis] = 1.0
    R[..., j, j], R[..., j, k], R[..., k, j], R[..., k, k] = c, -s, s, c
    return R


def euler_to_matrix_np(axes: str, degrees: np.ndarray) -> np.ndarray:
    """(N, k) angles in degrees about ``axes`` (k letters of XYZ), composed intrinsically -> (N, 3, 3).

    ``R = R_axes[0] · R_axes[1] · ...`` (scipy's ``Rotation.from_euler`` with upper-case axes; written
    out because importing scipy.spatial costs about 0.4 s of every command that reads a BVH, and a
    test checks it against scipy)."""
    degrees = np.asarray(degrees, dtype=np.float64).reshape(-1, len(axes))
    R = np.broadcast_to(np.eye(3), (degrees.shape[0], 3, 3)).copy()
    for i, a in enumerate(axes.upper()):
        R = R @ _axis_rotations_np("XYZ".index(a), np.deg2rad(degrees[:, i]))
    return R


def matrix_to_euler_np(R: np.ndarray, axes: str) -> np.ndarray:
    """(N, 3, 3) -> (N, k) intrinsic angles in degrees about ``axes`` (k of XYZ, in that order).

    Fewer than three axes are completed to three for the decomposition and the extra angles dropped
    (they are ~0 for a rotation the given axes can express). Three distinct axes (every BVH channel
    order) are decomposed in closed form, as scipy's ``Rotation.as_euler`` does (the first and last
    angle in (-180, 180], the middle one in [-90, 90]; at gimbal lock the last angle is 0 and the
    first takes the whole turn), without importing scipy.spatial (a test compares the two); repeated
    axes (proper Euler angles) go through scipy.
    """
    if not axes:
        return np.zeros((R.shape[0], 0))
    full = axes.upper() + "".join(a for a in "XYZ" if a not in axes.upper())
    if len(full) != 3 or len(set(full)) != 3:  # repeated axes: as before, through scipy
        import warnings

        from scipy.spatial.transform import Rotation

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ang = Rotation.from_matrix(R).as_euler(full, degrees=True)
        return ang[:, : len(axes)]
    i, j, k = ("XYZ".index(a) for a in full)
    s = 1.0 if (j - i) % 3 == 1 else -1.0  # +1 for the cyclic orders XYZ, YZX, ZXY
    R = np.asarray(R, dtype=np.float64)
    cos_b = np.hypot(R[:, i, i], R[:, i, j])
    beta = np.arctan2(s * R[:, i, k], cos_b)
    alpha = np.arctan2(-s * R[:, j, k], R[:, k, k])
    gamma = np.arctan2(-s * R[:, i, j], R[:, i, i])
    lock = cos_b < 1e-7  # gimbal lock: the first and last axes coincide; the first angle takes it all
    if lock.any():
        alpha = np.where(lock, np.arctan2(s * R[:, k, j], R[:, j, j]), alpha)
        gamma = np.where(lock, 0.0, gamma)
    return np.rad2deg(np.stack([alpha, beta, gamma], axis=-1))[:, : len(axes)]
