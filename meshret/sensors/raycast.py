"""Ray casting on a character's rest mesh: every hit along each ray (embree through trimesh), normals
that ignore UV seams, barycentric coordinates of the hits.

The machinery under :mod:`meshret.sensors.scs` (which decides which hit is a sensor); numpy float64,
lengths in the mesh's units (cm).
"""

from __future__ import annotations

import warnings

import numpy as np

from .bones import dominant_joints


def embree_available() -> bool:
    """Whether trimesh's embree intersector (embreex) imports."""
    try:
        import trimesh.ray.ray_pyembree  # noqa: F401
    except Exception:
        return False
    return True


class MeshQuery:
    """A character's rest mesh, its embree scene, welded vertex normals and dominant joints (built once)."""

    def __init__(self, character):
        import trimesh

        self.vertices = character.vertices.detach().cpu().numpy().astype(np.float64)
        self.faces = character.faces.detach().cpu().numpy()
        self.weights = character.weights.detach().cpu().numpy().astype(np.float64)
        self.mesh = trimesh.Trimesh(self.vertices, self.faces, process=False)
        if embree_available():
            from trimesh.ray.ray_pyembree import RayMeshIntersector
        else:  # pragma: no cover - depends on the platform
            warnings.warn("embreex is not installed: sensor ray casting falls back to trimesh's pure-python "
                          "intersector (about 2000x slower); pip install embreex", stacklevel=3)
            from trimesh.ray.ray_triangle import RayMeshIntersector
        self.intersector = RayMeshIntersector(self.mesh)
        self.uses_embree = type(self.intersector).__module__.endswith("ray_pyembree")
        self.face_normals, self.vertex_normals = welded_normals(self.vertices, self.faces)
        self.mesh.face_normals = self.face_normals  # trimesh's multi-hit loop needs them; do not recompute
        self.dominant = dominant_joints(character.weights)

    def cast(self, origins: np.ndarray, directions: np.ndarray):
        """Every hit along every ray: locations (H, 3), ray index (H,), triangle index (H,)."""
        return self.intersector.intersects_location(origins, directions, multiple_hits=True)


def welded_normals(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals (F, 3) and angle-weighted vertex normals (V, 3) over position-welded vertices.

    Vertices at the same position (UV seams) share one normal, so a seam does not bend the frames.
    """
    tri = v[f]  # (F, 3, 3)
    e = np.stack([tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 1], tri[:, 0] - tri[:, 2]], axis=1)  # edge k: k -> k+1
    cross = np.cross(e[:, 0], -e[:, 2])
    fn = cross / np.maximum(np.sqrt(np.einsum("ij,ij->i", cross, cross)), 1e-20)[:, None]
    e = e / np.maximum(np.sqrt(np.einsum("ijk,ijk->ij", e, e)), 1e-20)[..., None]
    # corner angle k between edge k (out of corner k) and edge k-1 reversed (into corner k)
    cos = -np.einsum("ijk,ijk->ij", e, np.roll(e, 1, axis=1))
    ang = np.arccos(np.clip(cos, -1.0, 1.0))  # (F, 3)
    # weld by rounded position (one int64 key per vertex)
    scale = max(float(np.ptp(v, axis=0).max()), 1e-9) * 1e-6
    qv = np.round((v - v.min(0)) / scale).astype(np.int64)
    key = (qv[:, 0] * 1_000_003 + qv[:, 1]) * 1_000_033 + qv[:, 2]
    _, inverse = np.unique(key, return_inverse=True)
    inverse = inverse.reshape(-1)
    fw = inverse[f].reshape(-1)  # (3F,) welded corner vertices
    contrib = (ang[:, :, None] * fn[:, None, :]).reshape(-1, 3)
    n_w = int(inverse.max()) + 1
    vn = np.stack([np.bincount(fw, weights=contrib[:, c], minlength=n_w) for c in range(3)], axis=1)
    vn /= np.maximum(np.sqrt(np.einsum("ij,ij->i", vn, vn)), 1e-20)[:, None]
    return fn, vn[inverse]


_QUERIES: dict[str, MeshQuery] = {}


def mesh_query(character) -> MeshQuery:
    """The character's :class:`MeshQuery`, built once per mesh content (the 16 latest kept)."""
    key = character.digest()
    q = _QUERIES.get(key)
    if q is None:
        if len(_QUERIES) >= 16:
            _QUERIES.pop(next(iter(_QUERIES)))
        q = _QUERIES[key] = MeshQuery(character)
    return q


def barycentric(tri: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(n, 3, 3) triangles, (n, 3) points in their planes -> (n, 3) barycentric coordinates."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1, v2 = b - a, c - a, p - a
    d00, d01, d11 = (v0 * v0).sum(-1), (v0 * v1).sum(-1), (v1 * v1).sum(-1)
    d20, d21 = (v2 * v0).sum(-1), (v2 * v1).sum(-1)
    den = np.maximum(d00 * d11 - d01 * d01, 1e-20)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    return np.stack([1 - v - w, v, w], axis=-1)


def clear_mesh_queries() -> None:
    """Forget the built :class:`MeshQuery` objects."""
    _QUERIES.clear()
