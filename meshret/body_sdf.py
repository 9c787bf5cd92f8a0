"""A fast, differentiable inside / signed-distance query of a posed character's body (arms excluded).

The exact inside test, the penetration metric's winding number (:mod:`meshret.metrics.penetration`,
~17 ms per frame for all arm vertices), is far too slow to sit in every step of an optimisation over
a whole clip, and it has no useful gradient. :class:`BodySDF` is the cheap stand-in:

- **Built once per character, in the rest pose.** The body surface is the metric's own one (the mesh
  minus the arm faces, the shoulder cuts capped: :func:`~meshret.metrics.penetration.split_body`).
  Its signed distance (cm, negative inside) is sampled on a regular grid over the body's bounding
  box (``voxel`` cm, default 1), and every body joint ``j`` gets a coarser *region* grid
  ``m_j(x) = w_j(x) / max_k w_k(x)``: the skin weights of the nearest body vertices, relative to the
  dominant one (1 where ``j`` dominates, 0 far from it).
- **Posed by rigid pieces.** A posed point ``x`` is mapped into every body joint's rest space with
  the inverse of that joint's skinning transform, ``x_j = A_j⁻¹ x``, and the body is the union of its
  rigidly moved pieces: ``s(x) = min_j [ sdf(x_j) + β · relu(m0 − m_j(x_j)) / m0 ]`` (``β`` = :data:`PENALTY`,
  ``m0`` = 0.6), so piece ``j`` counts only where it owns the rest surface. In the rest pose this is
  the rest body's signed distance exactly; under a pose it is exact wherever LBS is rigid, and at a
  bending joint it is the union of the two neighbouring pieces. Samples use trilinear
  :func:`torch.nn.functional.grid_sample`, so ``s`` is differentiable in ``x`` (and in the
  transforms; callers that must only move the arms detach them).

The grid is built with libigl's signed distance, signed by its fast winding number
(``igl.signed_distance(..., SIGNED_DISTANCE_TYPE_FAST_WINDING_NUMBER)``): the Mixamo bodies are not
watertight (see the penetration module), so a pseudo-normal or ray-parity sign would be wrong near
holes; libigl is a well-kept C++ implementation (AABB tree + Barill et al. 2018) and does the ~10⁶
grid points in seconds, where our own torch winding tree is built for arm vertices per frame.
Results are cached by the character's content (``character.digest()``), like the sensors, in
memory and under ``$MESHRET_CACHE`` (``~/.cache/meshret/sensors`` by default).

Agreement with the exact winding number is tested in ``tests/test_body_sdf.py`` (sign of posed arm
vertices, depth in cm) on real and procedural bodies.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import torch

#: Bump when the grid construction changes; part of the cache key.
VERSION = 2

#: cm added to a piece's distance where it owns none of the rest surface (deeper than any body).
PENALTY = 100.0

_MEMORY: dict[str, "BodySDF"] = {}


@dataclass
class BodySDF:
    """Signed-distance grid of a character's rest body and the body joints' region grids.

    Attributes:
        sdf: (1, 1, D, H, W) signed distance in cm (negative inside), grid index order (z, y, x).
        region: (J, 1, d, h, w) ``m_j`` of each body joint (coarser grid over the same box).
        weights: (1, J, d, h, w) the pieces' skin weights there, normalised (for the inverse LBS).
        joints: (J,) canonical joint indices of the pieces.
        lo, hi: (3,) the box's corners in rest space (cm); both grids span it exactly.
        voxel: the signed-distance grid's spacing (cm).
    """

    sdf: torch.Tensor
    region: torch.Tensor
    weights: torch.Tensor
    joints: torch.Tensor
    lo: torch.Tensor
    hi: torch.Tensor
    voxel: float
    threshold: float = 0.6

    def to_dict(self) -> dict:
        return {"sdf": self.sdf, "region": self.region, "weights": self.weights, "joints": self.joints, "lo": self.lo, "hi": self.hi,
                "voxel": torch.tensor(self.voxel), "threshold": torch.tensor(self.threshold)}

    @classmethod
    def from_dict(cls, d: dict) -> "BodySDF":
        return cls(d["sdf"], d["region"], d["weights"], d["joints"], d["lo"], d["hi"], float(d["voxel"]), float(d["threshold"]))

    def _normalised(self, p: torch.Tensor) -> torch.Tensor:
        """Rest-space points (..., 3) -> grid_sample coordinates in [-1, 1] (x, y, z order)."""
        return (p - self.lo) / (self.hi - self.lo) * 2.0 - 1.0

    def rest_query(self, points: torch.Tensor) -> torch.Tensor:
        """(P, 3) rest-space points -> (P,) the rest body's signed distance (cm, trilinear)."""
        g = self._normalised(points).reshape(1, 1, 1, -1, 3)
        return torch.nn.functional.grid_sample(self.sdf, g, align_corners=True, padding_mode="border").reshape(-1)

    def region_boxes(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(lo, hi)``: (J, 3) per piece, the box in grid_sample coordinates (x, y, z in [-1, 1]) outside
        which its region grid reads exactly 0 (the voxels where ``m_j > 0``, widened by two voxels: one is
        the reach of trilinear interpolation, the other a margin for rounding; a side that touches the
        grid's border is open, as the border padding repeats it). Computed once per grid."""
        boxes = getattr(self, "_boxes", None)
        if boxes is None:
            nz = self.region[:, 0] > 0  # (J, d, h, w), index order (z, y, x)
            J = nz.shape[0]
            lo = torch.full((J, 3), -float("inf"), dtype=self.region.dtype)
            hi = torch.full((J, 3), float("inf"), dtype=self.region.dtype)
            for axis in range(3):  # grid axis (z, y, x) -> coordinate 2 - axis
                n = nz.shape[1 + axis]
                occupied = nz.movedim(1 + axis, 1).flatten(2).any(-1)  # (J, n)
                for j in range(J):
                    idx = torch.nonzero(occupied[j]).squeeze(1)
                    if len(idx) == 0:  # a piece that owns nothing: an empty box
                        lo[j], hi[j] = float("inf"), -float("inf")
                        continue
                    # two voxels out, not one: a rounding of the normalised coordinate cannot cross it
                    first, last = int(idx.min()) - 2, int(idx.max()) + 2
                    if first > 0:
                        lo[j, 2 - axis] = 2.0 * first / (n - 1) - 1.0
                    if last < n - 1:
                        hi[j, 2 - axis] = 2.0 * last / (n - 1) - 1.0
            boxes = self._boxes = (lo, hi)
        return boxes

    def _in_boxes(self, g: torch.Tensor) -> torch.Tensor:
        """(J, ..., 3) grid_sample coordinates of each piece's local points -> (J, ...) bool: inside the
        piece's :meth:`region_boxes` box."""
        lo, hi = self.region_boxes()
        shape = (g.shape[0],) + (1,) * (g.ndim - 2) + (3,)
        return ((g >= lo.reshape(shape).to(g.dtype)) & (g <= hi.reshape(shape).to(g.dtype))).all(-1)

    def _regions_in_boxes(self, g: torch.Tensor) -> torch.Tensor:
        """(J, ..., 3) grid_sample coordinates of each piece's local points -> (J, ...) ``m_j``, read
        only inside each piece's :meth:`region_boxes` (0 outside, exactly what the grid gives there). On
        a Mixamo body's arm samples about a fifth of the (piece, point) pairs lie in a box, and reading
        the region grids was the largest part of the push-out's time."""
        inside = self._in_boxes(g)
        m = torch.zeros(g.shape[:-1], dtype=g.dtype, device=g.device)
        for j in range(g.shape[0]):
            sel = inside[j]
            pts = g[j][sel]
            if len(pts):
                m[j][sel] = torch.nn.functional.grid_sample(self.region[j:j + 1], pts.reshape(1, 1, 1, -1, 3),
                                                            align_corners=True, padding_mode="border").reshape(-1)
        return m

    def query(self, points: torch.Tensor, A_R: torch.Tensor, A_t: torch.Tensor, skip_far: bool = False) -> torch.Tensor:
        """Signed distance of posed points to the posed body (cm, negative inside).

        Args:
            points: (T, P, 3) posed points (cm).
            A_R, A_t: (T, 22, 3, 3), (T, 22, 3) the pose's skinning transforms
                (:func:`~meshret.kinematics.skinning_transforms`).
            skip_far: sample the distance grid only where a piece owns some of the rest surface
                (``m_j > 0``; the coarse region grids are read first). Elsewhere the piece's distance
                counts as 0, so its value is :data:`PENALTY` instead of ``sdf + PENALTY``: a point
                whose every piece is such reads about :data:`PENALTY` cm (far outside) instead of at
                least ``PENALTY`` minus the body's depth; the answer is unchanged wherever any piece
                owns the surface near the point. 1.8× faster on Goblin_D_Shareyko's arm samples (most lie
                in one or two pieces' regions).

        Returns:
            (T, P) signed distances, differentiable in ``points`` and the transforms.
        """
        T, P, _ = points.shape
        J = len(self.joints)
        R, t = A_R[:, self.joints], A_t[:, self.joints]  # (T, J, 3, 3), (T, J, 3)
        with torch.no_grad():  # every piece, to find each point's nearest-surface piece
            # x_j = R_jᵀ (x − t_j), for every piece j: (J, T, P, 3)
            local = torch.einsum("tjba,tpb->jtpa", R, points) - torch.einsum("tjba,tjb->jta", R, t)[:, :, None]
            g = self._normalised(local)
            if skip_far:  # each piece's region read only inside the box where it can be nonzero
                m = self._regions_in_boxes(g)
                near = m > 0
                s = torch.zeros(J, T, P, dtype=points.dtype, device=points.device)
                s[near] = torch.nn.functional.grid_sample(self.sdf, g[near].reshape(1, 1, 1, -1, 3), align_corners=True,
                                                          padding_mode="border").reshape(-1)
            else:
                m = torch.nn.functional.grid_sample(self.region, g.reshape(J, 1, 1, T * P, 3), align_corners=True,
                                                    padding_mode="border").reshape(J, T, P)
                s = torch.nn.functional.grid_sample(self.sdf, g.reshape(1, 1, 1, -1, 3), align_corners=True,
                                                    padding_mode="border").reshape(J, T, P)
            # a piece outside its own region is pushed far out (PENALTY cm at m = 0), without gradient:
            # the push-out follows the surface's distance field, not the region boundaries
            penalty = PENALTY * torch.relu(self.threshold - m) / self.threshold
            best = (s + penalty).min(0)
        if not (torch.is_grad_enabled() and (points.requires_grad or A_R.requires_grad or A_t.requires_grad)):
            return best.values
        # the min's gradient reaches only the winning piece: sample that piece alone, differentiably (the
        # same value; the backward pass costs 1/J of sampling every piece)
        j = best.indices  # (T, P)
        R_j = torch.gather(R, 1, j[..., None, None].expand(T, P, 3, 3))  # (T, P, 3, 3)
        t_j = torch.gather(t, 1, j[..., None].expand(T, P, 3))
        local_j = torch.einsum("tpba,tpb->tpa", R_j, points - t_j)
        s_j = torch.nn.functional.grid_sample(self.sdf, self._normalised(local_j).reshape(1, 1, 1, -1, 3),
                                              align_corners=True, padding_mode="border").reshape(T, P)
        return s_j + torch.gather(penalty, 0, j[None])[0]

    def near_cells(self, margin: float) -> torch.Tensor:
        """(J, d − 1, h − 1, w − 1) bool, per piece and cell of the region grid (index order z, y, x): whether
        a point there may read a value under ``margin`` cm from that piece, i.e. whether some region-grid
        corner of the cell or of its neighbours has ``m_j > 0`` *and* some distance-grid voxel over the cell,
        widened by one voxel, is under ``margin``. Everywhere else trilinear reads give ``m_j = 0`` (the
        piece's value is :data:`PENALTY`) or a distance of at least ``margin`` (a trilinear read is a convex
        combination of its corners), so the piece cannot decide :meth:`push_depths` there; the widening by
        one cell / voxel covers the rounding of a point's cell index. Computed once per grid and margin."""
        cache = self.__dict__.setdefault("_near_cells", {})
        key = float(margin)
        if key not in cache:
            fine = self.sdf[0, 0] < margin  # (D, H, W)
            owned = self.region[:, 0] > 0  # (J, d, h, w)
            for axis in range(3):
                n_f, n_c = fine.shape[axis], owned.shape[1 + axis]
                c = torch.arange(n_c - 1)
                ratio = (n_f - 1) / (n_c - 1)
                f_lo = (torch.floor(c * ratio) - 1).clamp(min=0).long()
                f_hi = (torch.ceil((c + 1) * ratio) + 1).clamp(max=n_f - 1).long()
                fine = _range_any(fine, axis, f_lo, f_hi)
                owned = _range_any(owned, 1 + axis, (c - 1).clamp(min=0), (c + 2).clamp(max=n_c - 1))
            cache[key] = (owned & fine[None]).contiguous()
        return cache[key]

    def _near_pairs(self, local: torch.Tensor, margin: float) -> torch.Tensor:
        """(J, ..., 3) each piece's rest-space points (cm) -> (J, ...) bool: the (piece, point) pairs in a
        :meth:`near_cells` cell (the border padding's clamp included). The cell index is computed from the
        points in cm, not from grid_sample's coordinates: the two round differently by far less than the
        cell of widening :meth:`near_cells` allows."""
        occ = self.near_cells(margin)
        J, nz, ny, nx = occ.shape
        cells = torch.tensor([nx, ny, nz], dtype=local.dtype, device=local.device)  # cells per coordinate (x, y, z)
        scale = cells / (self.hi - self.lo).to(local.dtype)
        u = torch.addcmul(-self.lo.to(local.dtype) * scale, local, scale).floor_()
        for axis, n in enumerate((nx, ny, nz)):  # in place per coordinate: a broadcast minimum is 4x slower
            u[..., axis].clamp_(0, n - 1)
        # a flat index in float32 is exact below 2^24 (J·nz·ny·nx is a few million on a Mixamo body)
        exact = local.dtype if occ.numel() < 2 ** 24 else torch.float64
        flat = u.to(exact) @ torch.tensor([1.0, nx, nx * ny], dtype=exact, device=local.device)
        flat += (torch.arange(J, dtype=exact, device=local.device) * (nz * ny * nx)).reshape((J,) + (1,) * (local.ndim - 2))
        return occ.reshape(-1)[flat.long()]

    def push_depths(self, points: torch.Tensor, A_R: torch.Tensor, A_t: torch.Tensor, margin: float):
        """How far each posed point is inside ``margin`` cm of the body, and the piece that decides it.

        Exactly ``(margin − query(points, A_R, A_t, skip_far=True)).clamp(min=0)``, read in another order:
        only the (piece, point) pairs in a :meth:`near_cells` cell can give a value under ``margin`` (a
        piece's value is its distance plus a penalty >= 0 where it owns some surface, :data:`PENALTY`
        where it owns none), so the distance grid is read for those pairs alone, and the region grids for
        those whose distance is under ``margin`` (on a Mixamo body's arm samples 2–5 % of the pairs, where
        a box per piece read about a third).

        Args:
            points: (T, P, 3) posed points (cm); A_R, A_t: (T, 22, 3, 3), (T, 22, 3) skinning transforms.
            margin: cm, below :data:`PENALTY`.

        Returns:
            ``(depth, piece)``: (T, P) cm >= 0 and (T, P) long, the index into :attr:`joints` of the piece
            whose value is the minimum (where ``depth > 0``; -1 elsewhere). No gradient.
        """
        if not margin < PENALTY:
            raise ValueError(f"push_depths: margin {margin} cm must be below the penalty {PENALTY} cm")
        T, P, _ = points.shape
        J = len(self.joints)
        depth = torch.zeros(T, P, dtype=points.dtype, device=points.device)
        piece = torch.full((T, P), -1, dtype=torch.long, device=points.device)
        with torch.no_grad():
            R, t = A_R[:, self.joints], A_t[:, self.joints]
            local = torch.einsum("tjba,tpb->jtpa", R, points) - torch.einsum("tjba,tjb->jta", R, t)[:, :, None]
            pair = self._near_pairs(local, margin).nonzero(as_tuple=True)  # (piece, frame, point) indices
            gp = self._normalised(local[pair])  # (N, 3) grid_sample coordinates
            s = torch.nn.functional.grid_sample(self.sdf, gp.reshape(1, 1, 1, -1, 3), align_corners=True,
                                                padding_mode="border").reshape(-1)
            under = s < margin
            if not bool(under.any()):
                return depth, piece
            pair, gp, s = tuple(i[under] for i in pair), gp[under], s[under]
            m = torch.zeros_like(s)
            for j in torch.unique(pair[0]).tolist():  # each piece's region grid at its own pairs
                sel = pair[0] == j
                m[sel] = torch.nn.functional.grid_sample(self.region[j:j + 1], gp[sel].reshape(1, 1, 1, -1, 3),
                                                         align_corners=True, padding_mode="border").reshape(-1)
            # what query(skip_far=True) adds up: a piece's distance only where it owns some surface
            value = torch.full((J, T, P), float("inf"), dtype=points.dtype, device=points.device)
            value[pair] = torch.where(m > 0, s, torch.zeros_like(s)) + PENALTY * torch.relu(self.threshold - m) / self.threshold
            best = value.min(0)
            depth = (margin - best.values).clamp(min=0.0)
            piece = torch.where(depth > 0, best.indices, piece)
        return depth, piece

    def piece_gradient(self, points: torch.Tensor, A_R: torch.Tensor, A_t: torch.Tensor, piece: torch.Tensor):
        """(N, 3) gradient of piece ``piece`` (N,)'s distance at posed ``points`` (N, 3), with ``A_R``, ``A_t``
        (N, 22, 3, 3), (N, 22, 3) each point's frame's transforms: what :meth:`query`'s gradient is where
        that piece is the minimum (to float rounding), without reading every piece again."""
        R = A_R[:, self.joints].gather(1, piece[:, None, None, None].expand(-1, 1, 3, 3))  # (N, 1, 3, 3)
        t = A_t[:, self.joints].gather(1, piece[:, None, None].expand(-1, 1, 3))  # (N, 1, 3)
        with torch.enable_grad():
            x = points.detach()[:, None].requires_grad_(True)  # (N, 1, 3)
            local = torch.einsum("tpba,tpb->tpa", R, x - t)
            s = torch.nn.functional.grid_sample(self.sdf, self._normalised(local).reshape(1, 1, 1, -1, 3),
                                                align_corners=True, padding_mode="border")
            (grad,) = torch.autograd.grad(s.sum(), x)
        return grad[:, 0]

    def inside(self, points: torch.Tensor, A_R: torch.Tensor, A_t: torch.Tensor) -> torch.Tensor:
        """(T, P) bool: the posed points the fast query finds inside the body (no gradient)."""
        with torch.no_grad():
            return self.query(points, A_R, A_t) < 0


def _range_any(mask: torch.Tensor, axis: int, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """``mask`` (bool) with dimension ``axis`` replaced by one entry per range: whether any of
    ``mask[..., lo[k]:hi[k] + 1, ...]`` along it is true (``lo``, ``hi``: (K,) long, inclusive)."""
    count = torch.cumsum(mask.to(torch.int32), axis)
    count = torch.cat([torch.zeros_like(count.narrow(axis, 0, 1)), count], axis)
    return (count.index_select(axis, hi + 1) - count.index_select(axis, lo)) > 0


def _grid_points(lo: np.ndarray, n: np.ndarray, step: np.ndarray) -> np.ndarray:
    """(D*H*W, 3) points of an (n_x, n_y, n_z) grid in (z, y, x) order, x fastest (grid_sample's layout)."""
    axes = [lo[i] + step[i] * np.arange(n[i]) for i in range(3)]
    z, y, x = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    return np.stack([x.ravel(), y.ravel(), z.ravel()], 1)


def build_body_sdf(character, voxel: float = 1.0, region_voxel: float = 2.0, pad: float = 6.0,
                   min_vertices: int = 20) -> BodySDF:
    """Build the grids of a character (see the module docstring); ~1–3 s for a Mixamo body.

    Args:
        voxel: signed-distance grid spacing (cm).
        region_voxel: region grid spacing (cm); skin weights vary slowly.
        pad: margin around the body's box (cm); points beyond it read the border (outside).
        min_vertices: a joint becomes a piece when it dominates at least this many body vertices.
    """
    import igl
    from scipy.spatial import cKDTree

    from .metrics.penetration import split_body

    rest = character.vertices.float()
    split = split_body(character.faces, character.parts, rest)
    verts = split.extend(rest[None])[0].double().numpy()
    faces = split.faces.numpy().astype(np.int64)
    used = np.unique(faces)
    lo = verts[used].min(0) - pad
    hi = verts[used].max(0) + pad
    n = np.maximum(2, np.ceil((hi - lo) / voxel).astype(int) + 1)
    hi = lo + (n - 1) * voxel  # the grid spans the box exactly
    pts = _grid_points(lo, n, np.full(3, voxel))
    s, _, _, _ = igl.signed_distance(pts, verts, faces, sign_type=igl.SIGNED_DISTANCE_TYPE_FAST_WINDING_NUMBER)
    sdf = torch.tensor(s, dtype=torch.float32).reshape(1, 1, int(n[2]), int(n[1]), int(n[0]))

    # pieces: the joints that dominate body vertices; region weights from the 4 nearest body vertices
    w = character.weights.float()
    body_v = split.body_index
    dom = w[body_v].argmax(1)
    counts = torch.bincount(dom, minlength=w.shape[1])
    joints = (counts >= min_vertices).nonzero()[:, 0]
    wb = w[body_v][:, joints]
    wb = wb / wb.sum(1, keepdim=True).clamp_min(1e-8)
    nr = np.maximum(2, np.ceil((hi - lo) / region_voxel).astype(int) + 1)
    step_r = (hi - lo) / (nr - 1)
    rpts = _grid_points(lo, nr, step_r)
    dist, idx = cKDTree(rest[body_v].double().numpy()).query(rpts, k=4)
    inv = torch.tensor(1.0 / np.maximum(dist, 1e-3), dtype=torch.float32)
    wg = (wb[torch.as_tensor(idx)] * inv[..., None]).sum(1) / inv.sum(1, keepdim=True)  # (Pr, J)
    m = wg / wg.max(1, keepdim=True).values.clamp_min(1e-8)
    shape = (int(nr[2]), int(nr[1]), int(nr[0]))
    region = m.T.reshape(len(joints), 1, *shape).contiguous()
    weights = wg.T.reshape(1, len(joints), *shape).contiguous()
    return BodySDF(sdf, region, weights, joints, torch.tensor(lo, dtype=torch.float32), torch.tensor(hi, dtype=torch.float32),
                   float(voxel))


def body_sdf(character, voxel: float = 1.0, cache: bool | str = True) -> BodySDF:
    """The character's :class:`BodySDF`, cached by content (memory and ``$MESHRET_CACHE``), like the sensors."""
    from .atomic import atomic_torch_save
    from .sensors.scs import cache_dir

    key = f"bodysdf-{character.digest()}-{voxel:g}-{VERSION}"
    if cache and key in _MEMORY:
        return _MEMORY[key]
    path = cache_dir() / f"{key}.pt"
    out = None
    if cache is True and path.exists():
        try:
            out = BodySDF.from_dict(torch.load(path, weights_only=True))
        except Exception:  # a corrupt or foreign file: rebuild and overwrite
            out = None
    if out is None:
        out = build_body_sdf(character, voxel)
        if cache is True:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                atomic_torch_save(out.to_dict(), path)
            except OSError as exc:  # a read-only home must not stop a retarget
                warnings.warn(f"could not write the body SDF cache {path}: {exc}", stacklevel=2)
    if cache:
        _MEMORY[key] = out
    return out
