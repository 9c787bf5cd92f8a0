"""Ray casting on a character's rest mesh: every hit along each ray (embree, through embreex directly),
normals that ignore UV seams, barycentric coordinates of the hits.

The machinery under :mod:`meshret.sensors.scs` (which decides which hit is a sensor); numpy float64,
lengths in the mesh's units (cm).
"""

from __future__ import annotations

import warnings

import numpy as np

from .bones import dominant_joints


def embree_available() -> bool:
    """Whether embree (embreex) imports."""
    try:
        import embreex.rtcore_scene  # noqa: F401
    except Exception:
        return False
    return True


class EmbreeRays:
    """Every hit along every ray, through embree (embreex) directly.

    This is trimesh's multi-hit loop (``trimesh.ray.ray_pyembree.RayMeshIntersector.intersects_id``,
    trimesh 4-5: the same scaled float32 scene, base offset, plane-line hit locations, stuck-ray offset
    doubling, at most 100 hits a ray), step for step, so the hits are the ones trimesh returns (a test
    compares them). Why not trimesh's class: importing trimesh imports scipy.spatial, scipy.sparse and
    networkx, about 1 s of a ``meshret retarget`` onto a new character, which should take 3 s in all
    (issue 18); embreex alone imports in milliseconds.

    Args:
        vertices: (V, 3) float64, cm; faces: (F, 3) int; face_normals: (F, 3) unit normals of the faces.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, face_normals: np.ndarray):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        referenced = np.zeros(len(vertices), dtype=bool)
        referenced[faces] = True
        used = vertices[referenced]
        scale = float(((used.max(0) - used.min(0)) ** 2).sum() ** 0.5)  # the AABB diagonal (trimesh's scale)
        if scale < np.finfo(np.float64).resolution * 100:
            scale = 1.0
        self.base_offset = max(1e-8, scale * 1e-6)
        self.origin = vertices.min(axis=0)
        self.factor = 100.0 / scale  # the scene in a ~100-unit box, for float32 precision
        self.scene = rtcore_scene.EmbreeScene()
        TriangleMesh(scene=self.scene, vertices=((vertices - self.origin) * self.factor).astype(np.float32),
                     indices=faces.astype(np.int32))
        self.plane_origins = vertices[faces[:, 0]]
        self.plane_normals = face_normals

    def _run(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        return self.scene.run(((origins - self.origin) * self.factor).astype(np.float32), directions.astype(np.float32))

    def intersects_location(self, ray_origins, ray_directions, multiple_hits: bool = True, max_hits: int = 100):
        """(H, 3) hit locations, (H,) ray index, (H,) triangle index (trimesh's signature)."""
        origins = np.array(ray_origins, dtype=np.float64)
        directions = np.array(ray_directions, dtype=np.float64)
        norm = np.sqrt(np.dot(directions * directions, [1.0] * directions.shape[1]))
        ok = norm > np.finfo(np.float64).resolution * 100
        norm[ok] **= -1
        directions = directions * norm.reshape((-1, 1))
        tris, rays, locs = [np.zeros(0, dtype=np.int64)], [np.zeros(0, dtype=np.int64)], [np.zeros((0, 3))]
        offsets = directions * self.base_offset
        last_hit = np.full(len(origins), -1, dtype=np.int64)
        live = np.arange(len(origins))
        for _ in range(max_hits):
            query = self._run(origins[live], directions[live])
            hit = query != -1
            if not hit.any():
                break
            hit_rays, hit_tris = live[hit], query[hit]
            dupe = last_hit[hit_rays] == hit_tris  # stuck on the face it hit last time
            last_hit[hit_rays] = hit_tris
            ok_rays, ok_tris, dupe_rays = hit_rays[~dupe], hit_tris[~dupe], hit_rays[dupe]
            # where each clean hit lands on its triangle's plane (near-parallel rays dropped)
            po, pn = self.plane_origins[ok_tris], self.plane_normals[ok_tris]
            lo, ld = origins[ok_rays], directions[ok_rays]
            proj_ori = np.dot((po - lo) * pn, [1.0] * 3)
            proj_dir = np.dot(ld * pn, [1.0] * 3)
            valid = np.abs(proj_dir) > 1e-5
            on_plane = ld[valid] * np.divide(proj_ori[valid], proj_dir[valid]).reshape((-1, 1))
            on_plane += lo[valid]
            ok_rays, ok_tris = ok_rays[valid], ok_tris[valid]
            locs.append(on_plane)
            tris.append(ok_tris)
            rays.append(ok_rays)
            if not multiple_hits:
                break
            origins[ok_rays] = on_plane + offsets[ok_rays]
            offsets[ok_rays] = directions[ok_rays] * self.base_offset
            offsets[dupe_rays] *= 2.0
            origins[dupe_rays] += offsets[dupe_rays]
            live = np.concatenate([ok_rays, dupe_rays])
        return np.concatenate(locs), np.concatenate(rays), np.concatenate(tris)


class MeshQuery:
    """A character's rest mesh, its embree scene, welded vertex normals and dominant joints (built once)."""

    def __init__(self, character):
        self.vertices = character.vertices.detach().cpu().numpy().astype(np.float64)
        self.faces = character.faces.detach().cpu().numpy()
        self.weights = character.weights.detach().cpu().numpy().astype(np.float64)
        self.face_normals, self.vertex_normals = welded_normals(self.vertices, self.faces)
        if embree_available():
            self.intersector = EmbreeRays(self.vertices, self.faces, self.face_normals)
        else:  # pragma: no cover - depends on the platform
            import trimesh
            from trimesh.ray.ray_triangle import RayMeshIntersector

            warnings.warn("embreex is not installed: sensor ray casting falls back to trimesh's pure-python "
                          "intersector (about 2000x slower); pip install embreex", stacklevel=3)
            self.mesh = trimesh.Trimesh(self.vertices, self.faces, process=False)
            self.mesh.face_normals = self.face_normals  # trimesh's multi-hit loop needs them; do not recompute
            self.intersector = RayMeshIntersector(self.mesh)
        self.uses_embree = isinstance(self.intersector, EmbreeRays)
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
