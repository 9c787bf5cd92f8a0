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


#: how the arm samples are spread: by surface area, or over the arm vertices (the penetration metric's
#: measure: the share of arm *vertices* inside the body)
ARM_SAMPLINGS = ("area", "vertex")


def surface_samples(character, n_arm: int = 128, n_body: int = 448, seed: int = 0, arm_by: str = "area") -> SurfaceSamples:
    """Samples of ``character`` (its rest mesh, skin weights and part labels); the same arguments give the
    same samples (seeded), so recent ones are reused.

    ``arm_by``: ``"area"`` spreads the arm samples by surface area; ``"vertex"`` draws them among the arm
    vertices, each equally likely, so the share of them inside the body estimates the penetration
    metric's share of arm vertices: on a rig whose hands carry most of the arm's vertices on a third of
    its area (the FBX SPY: 69 % of the vertices, 33 % of the area; the glTF Soldier 66 % and 19 %) the
    area samples under-count a sinking hand two to three times.
    """
    if arm_by not in ARM_SAMPLINGS:
        raise ValueError(f"arm samples by {arm_by!r}: expected one of {ARM_SAMPLINGS}")
    digest = getattr(character, "digest", None)
    key = (digest(), int(n_arm), int(n_body), int(seed), arm_by) if callable(digest) else None
    if key is not None and key in _RECENT:
        return _RECENT[key]
    out = _draw_samples(character, n_arm, n_body, seed, arm_by)
    if key is not None:
        if len(_RECENT) >= _RECENT_SIZE:
            _RECENT.pop(next(iter(_RECENT)))
        _RECENT[key] = out
    return out


def _vertex_sample(vertices: np.ndarray, faces: np.ndarray, weights: np.ndarray, chosen: np.ndarray, count: int,
                   seed: int):
    """``count`` of the ``chosen`` (boolean (V,)) vertices drawn uniformly (seeded; without replacement
    while there are enough), with the mesh's area-weighted vertex normals and their own skin weights."""
    import trimesh

    idx = np.flatnonzero(chosen)
    rng = np.random.default_rng(seed)
    pick = idx[rng.choice(len(idx), size=count, replace=count > len(idx))]
    normals = trimesh.Trimesh(vertices, faces, process=False).vertex_normals[pick]
    rows = np.concatenate([vertices[pick][:, None], _frames(np.asarray(normals, dtype=np.float64))], 1)
    return rows, weights[pick]


def _draw_samples(character, n_arm: int, n_body: int, seed: int, arm_by: str = "area") -> SurfaceSamples:
    v = character.vertices.double().numpy()
    f = character.faces.long().numpy()
    w = character.weights.double().numpy()
    arm = np.isin(character.parts.numpy(), ARM_LABELS)
    on_arm = arm[f]
    if arm_by == "vertex":
        arm_rows, arm_w = _vertex_sample(v, f, w, arm, n_arm, seed)
    else:
        arm_rows, arm_w = _sample(v, f[on_arm.all(1)], w, n_arm, seed)
    body_rows, body_w = _sample(v, f[~on_arm.any(1)], w, n_body, seed + 1)
    rows = torch.as_tensor(np.concatenate([arm_rows, body_rows]), dtype=torch.float32)
    return SurfaceSamples(rows, torch.as_tensor(np.concatenate([arm_w, body_w]), dtype=torch.float32), n_arm)


def stack_samples(characters, n_arm: int = 128, n_body: int = 448, seed: int = 0, arm_by: str = "area") -> SurfaceSamples:
    """Samples of several characters stacked: rows (C, P, 4, 3), weights (C, P, 22)."""
    sets = [surface_samples(c, n_arm, n_body, seed, arm_by) for c in characters]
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
