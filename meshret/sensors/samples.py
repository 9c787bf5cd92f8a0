"""Skinned surface samples: points spread evenly over a character's arms and over the rest of its body.

The sensors are few where the penetration metric counts many vertices (16 per bone), so a push-out
term on sensors alone lets a hand sink between them. These samples are drawn by area
(``trimesh.sample.sample_surface``, seeded: the same character always gets the same points) from the
arm sub-mesh (faces whose three vertices are arm vertices, hands included, as the metric's split) and
from the body sub-mesh (faces with no arm vertex); each carries the barycentric blend of its face's
skin weights and, as a frame ``[n; t; b]``, the face normal, so :func:`meshret.sensors.pose_sensors`
poses them like sensors.

Shapes: :class:`SurfaceSamples` holds (P, 4, 3) rows and (P, 22) weights with the ``n_arm`` arm samples
first; :func:`stack_samples` stacks characters to (C, P, 4, 3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..skeleton import PART_INDEX

ARM_LABELS = (PART_INDEX["left_arm"], PART_INDEX["right_arm"])


@dataclass
class SurfaceSamples:
    """Area-spread samples of one character: ``rows`` (P, 4, 3) ``[p; n; t; b]`` in cm (rest pose),
    ``weights`` (P, 22) skin weights, the first ``n_arm`` of them on the arms."""

    rows: torch.Tensor
    weights: torch.Tensor
    n_arm: int


def _frames(normals: np.ndarray) -> np.ndarray:
    """(P, 3) unit normals -> (P, 3, 3) orthonormal rows ``[n; t; b]``."""
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t = np.cross(normals, helper)
    t /= np.linalg.norm(t, axis=1, keepdims=True).clip(1e-9)
    return np.stack([normals, t, np.cross(normals, t)], 1)


def _sample(vertices: np.ndarray, faces: np.ndarray, weights: np.ndarray, count: int, seed: int):
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    points, face = trimesh.sample.sample_surface(mesh, count, seed=seed)
    bary = trimesh.triangles.points_to_barycentric(mesh.triangles[face], points)
    w = np.einsum("pk,pkj->pj", bary, weights[faces[face]])
    w = w / w.sum(1, keepdims=True).clip(1e-9)
    rows = np.concatenate([points[:, None], _frames(mesh.face_normals[face])], 1)
    return rows, w


#: recent samples by (character digest, n_arm, n_body, seed): a clip retargeted onto the same target again
#: (every call of the arm placement draws them) reuses them; the few most recent are kept
_RECENT: dict[tuple, SurfaceSamples] = {}
_RECENT_SIZE = 8


def surface_samples(character, n_arm: int = 128, n_body: int = 448, seed: int = 0) -> SurfaceSamples:
    """Samples of ``character`` (its rest mesh, skin weights and part labels); the same arguments give the
    same samples (seeded), so recent ones are reused."""
    digest = getattr(character, "digest", None)
    key = (digest(), int(n_arm), int(n_body), int(seed)) if callable(digest) else None
    if key is not None and key in _RECENT:
        return _RECENT[key]
    out = _draw_samples(character, n_arm, n_body, seed)
    if key is not None:
        if len(_RECENT) >= _RECENT_SIZE:
            _RECENT.pop(next(iter(_RECENT)))
        _RECENT[key] = out
    return out


def _draw_samples(character, n_arm: int, n_body: int, seed: int) -> SurfaceSamples:
    v = character.vertices.double().numpy()
    f = character.faces.long().numpy()
    w = character.weights.double().numpy()
    arm = np.isin(character.parts.numpy(), ARM_LABELS)
    on_arm = arm[f]
    arm_rows, arm_w = _sample(v, f[on_arm.all(1)], w, n_arm, seed)
    body_rows, body_w = _sample(v, f[~on_arm.any(1)], w, n_body, seed + 1)
    rows = torch.as_tensor(np.concatenate([arm_rows, body_rows]), dtype=torch.float32)
    return SurfaceSamples(rows, torch.as_tensor(np.concatenate([arm_w, body_w]), dtype=torch.float32), n_arm)


def stack_samples(characters, n_arm: int = 128, n_body: int = 448, seed: int = 0) -> SurfaceSamples:
    """Samples of several characters stacked: rows (C, P, 4, 3), weights (C, P, 22)."""
    sets = [surface_samples(c, n_arm, n_body, seed) for c in characters]
    return SurfaceSamples(torch.stack([s.rows for s in sets]), torch.stack([s.weights for s in sets]), n_arm)


def proxy_signed_distance(points, surf_points, surf_normals, surf_valid=None, reach=None, return_normals=False):
    """Signed distance proxy of points to a posed surface sample: the height above the tangent plane of
    the nearest surface point (the push-out loss's and the arm placement's inside test).

    Args:
        points: (..., A, 3) query points; surf_points, surf_normals: (..., N, 3) (normals unit, outward);
        surf_valid: (..., N) bool or None; reach: (...,) distance beyond which a point counts as outside.

    Returns:
        (..., A) signed distances (positive outside), cm; points farther than ``reach`` from every
        surface point get +inf (they are away from the body). With ``return_normals`` also the
        (..., A, 3) normal of each point's nearest surface point.
    """
    d = torch.cdist(points, surf_points)
    if surf_valid is not None:
        d = d.masked_fill(~surf_valid[..., None, :], float("inf"))
    dmin, idx = d.min(-1)
    p = torch.gather(surf_points, -2, idx[..., None].expand(*idx.shape, 3))
    n = torch.gather(surf_normals, -2, idx[..., None].expand(*idx.shape, 3))
    s = ((points - p) * n).sum(-1)
    if reach is not None:
        s = torch.where(dmin < reach[..., None], s, torch.full_like(s, float("inf")))
    return (s, n) if return_normals else s
