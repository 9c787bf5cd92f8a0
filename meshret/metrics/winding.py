"""Generalized winding numbers of triangle meshes at query points (Jacobson et al. 2013).

The winding number of a surface at a point ``p`` is the signed solid angle the surface subtends at
``p`` over ``4π``: ``w(p) = Σ_f Ω_f(p) / 4π``. For a closed, consistently oriented mesh it is exactly
1 inside and 0 outside; for an open mesh (holes, cut-off parts, several overlapping shells) it
degrades gracefully: it is a smooth function of ``p`` that jumps by one across the surface and only
drifts away from 0 / 1 near the holes. ``w > 0.5`` is then a robust inside test, unlike ray parity,
which flips for every ray that slips through a hole. It depends on the geometry only, so split
vertices (UV seams), several components and non-manifold edges change nothing.

Solid angle of one triangle (van Oosterom and Strackee 1983), with ``a, b, c`` the corners minus ``p``::

    tan(Ω / 2) = a · (b × c) / (|a||b||c| + (a·b)|c| + (b·c)|a| + (c·a)|b|)

:func:`winding_number_exact` sums this over every triangle (``P × F`` work, chunked). :class:`WindingTree`
is the fast version of Barill et al. (2018, "Fast winding numbers for soups and clouds"): a balanced
binary tree over the triangles, built once per topology (heap layout, all leaves at one depth);
per frame every node gets its area-weighted centroid ``c``, its summed area vector ``N = Σ a_i``
(``a_i`` = area × unit normal), its first moment ``M = Σ (x_i − c) a_iᵀ`` and a bounding radius
``r``. A node farther than ``beta · r`` from a query point contributes its second-order far-field
expansion, with ``u = c − p`` and ``d = |u|``::

    Ω ≈ (u·N + tr M) / d³ − 3 uᵀ M u / d⁵

and nearer nodes are opened; leaves near the point are summed exactly. The walk is flattened to
two dense levels over groups of neighbouring query points, which suits torch on a CPU far better
than a per-point tree walk (Mousey: 16 instead of 95 ms/frame): a group is tested against all
nodes three levels above the leaves, then against the leaves of the nodes that some of its points
opened. The far-field terms of a whole (points × nodes) block come out of one small matrix
product, since ``|u|²``, ``u·N`` and ``uᵀMu`` are polynomials of degree ≤ 2 in ``p``; only the few
leaves within ``beta · r`` of a point are summed triangle by triangle. There are no per-point
Python loops, and a point costs a few hundred cheap terms plus a few leaves of exact solid angles
instead of all ``F`` triangles.
"""

from __future__ import annotations

import math

import numpy as np
import torch

FOUR_PI = 4.0 * math.pi


def solid_angles(points: torch.Tensor, tri: torch.Tensor) -> torch.Tensor:
    """Signed solid angles of triangles at points.

    Args:
        points: (*B, 3); tri: (*B, L, 3, 3) triangle corners (the same batch shape).

    Returns:
        (*B, L) solid angles in steradians, positive where ``p`` sees the triangle's back (the side
        opposite its right-handed normal), so a closed outward-facing mesh sums to 4π inside.
    """
    rel = tri - points[..., None, None, :]
    a, b, c = rel.unbind(-2)
    la, lb, lc = a.norm(dim=-1), b.norm(dim=-1), c.norm(dim=-1)
    det = (a * torch.linalg.cross(b, c, dim=-1)).sum(-1)
    den = la * lb * lc + (a * b).sum(-1) * lc + (b * c).sum(-1) * la + (c * a).sum(-1) * lb
    return 2.0 * torch.atan2(det, den)


def solid_angle_sums(points: torch.Tensor, tri: torch.Tensor) -> torch.Tensor:
    """Summed solid angles: (m, 3) points and (m, L, 3, 3) triangles -> (m,); same as
    ``solid_angles(points, tri).sum(-1)`` but written coordinate by coordinate (about twice as fast
    on CPU: no reductions over size-3 dimensions)."""
    px, py, pz = (points[:, None, i] for i in range(3))
    ax, ay, az = tri[..., 0, 0] - px, tri[..., 0, 1] - py, tri[..., 0, 2] - pz
    bx, by, bz = tri[..., 1, 0] - px, tri[..., 1, 1] - py, tri[..., 1, 2] - pz
    cx, cy, cz = tri[..., 2, 0] - px, tri[..., 2, 1] - py, tri[..., 2, 2] - pz
    la = (ax * ax + ay * ay + az * az).sqrt()
    lb = (bx * bx + by * by + bz * bz).sqrt()
    lc = (cx * cx + cy * cy + cz * cz).sqrt()
    det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
    den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc + (bx * cx + by * cy + bz * cz) * la
           + (cx * ax + cy * ay + cz * az) * lb)
    return 2.0 * torch.atan2(det, den).sum(-1)


def winding_number_exact(points: torch.Tensor, vertices: torch.Tensor, faces: torch.Tensor,
                         chunk: int = 1 << 18) -> torch.Tensor:
    """Brute-force winding numbers: (P, 3) points, (V, 3) vertices, (F, 3) faces -> (P,). ``P × F`` work."""
    tri = vertices[faces]  # (F, 3, 3)
    F = tri.shape[0]
    step = max(1, chunk // max(F, 1))
    out = [points.new_zeros(0)]
    for s in range(0, points.shape[0], step):
        pts = points[s:s + step]
        out.append(solid_angle_sums(pts, tri.expand(pts.shape[0], F, 3, 3)))
    return torch.cat(out) / FOUR_PI


class WindingTree:
    """A triangle tree for fast winding numbers of one mesh topology under changing vertex positions.

    Args:
        faces: (F, 3) triangles (vertex indices).
        reference_vertices: (V, 3) positions used only to build the tree (a rest or first pose); any
            later pose may be queried, the node bounds are recomputed per frame.
        leaf_size: most triangles per leaf.
    """

    def __init__(self, faces: torch.Tensor, reference_vertices: torch.Tensor, leaf_size: int = 8):
        faces = torch.as_tensor(faces, dtype=torch.int64).reshape(-1, 3)
        F = int(faces.shape[0])
        depth = max(0, math.ceil(math.log2(max(F, 1) / leaf_size))) if F else 0
        cent = torch.as_tensor(reference_vertices, dtype=torch.float64)[faces].mean(1).numpy()
        leaves: list[np.ndarray] = [np.arange(F)]
        for _ in range(depth):  # median split of every node along its longest axis; heap order
            nxt = []
            for idx in leaves:
                pts = cent[idx]
                axis = int(np.argmax(pts.max(0) - pts.min(0))) if len(idx) else 0
                half = len(idx) // 2
                part = np.argsort(pts[:, axis], kind="stable")
                nxt += [idx[part[:half]], idx[part[half:]]]
            leaves = nxt
        L = max([len(x) for x in leaves] + [1])
        table = np.full((len(leaves), L), F, dtype=np.int64)  # padding -> face F, a degenerate triangle
        for i, idx in enumerate(leaves):
            table[i, :len(idx)] = idx
        self.faces = faces
        self.num_faces = F
        self.depth = depth
        self.leaf_size = L
        self.leaf_faces = torch.from_numpy(table)  # (2**depth, L)
        self.leaf_valid = self.leaf_faces < F

    def level_stats(self, vertices: torch.Tensor):
        """Per-frame node data for every tree level, ``levels[d] = (c, N, trM, M, r)``.

        ``vertices`` (T, V, 3) -> c, N (T, 2**d, 3); trM, r (T, 2**d); M (T, 2**d, 3, 3).
        """
        T = vertices.shape[0]
        tri = vertices[:, self.faces]  # (T, F, 3, 3)
        tri = torch.cat([tri, tri.new_zeros(T, 1, 3, 3)], 1)[:, self.leaf_faces]  # (T, n, L, 3, 3)
        a = 0.5 * torch.linalg.cross(tri[..., 1, :] - tri[..., 0, :], tri[..., 2, :] - tri[..., 0, :], dim=-1)
        A = a.norm(dim=-1) + 1e-12 * self.leaf_valid  # padding weighs nothing
        x = tri.mean(-2)
        wsum = A.sum(-1)
        c = (A[..., None] * x).sum(-2) / wsum[..., None]
        N = a.sum(-2)
        M = ((x - c[..., None, :])[..., :, None] * a[..., None, :]).sum(-3)
        corner = (tri - c[..., None, None, :]).norm(dim=-1).amax(-1)
        r = (corner * self.leaf_valid).amax(-1)
        levels = [None] * (self.depth + 1)
        levels[self.depth] = (c, N, M, r, wsum)
        for d in range(self.depth - 1, -1, -1):
            c2, N2, M2, r2, w2 = (t.unflatten(1, (-1, 2)) for t in levels[d + 1])
            w = w2.sum(2)
            c = (w2[..., None] * c2).sum(2) / w[..., None]
            off = c2 - c[:, :, None]  # child centroid offsets; M shifts like a first moment
            M = (M2 + off[..., :, None] * N2[..., None, :]).sum(2)
            r = (off.norm(dim=-1) + r2).amax(2)
            levels[d] = (c, N2.sum(2), M, r, w)
        return [(c, N, M.diagonal(dim1=-2, dim2=-1).sum(-1), M, r) for c, N, M, r, _ in levels]

    @staticmethod
    def _coefficients(c, N, trM, M):
        """(13, 3, n) matrix turning point features [1, p, p⊗p] into (|c|²−2p·c, u·N + tr M, uᵀMu) per node."""
        n = c.shape[0]
        zeros = c.new_zeros(9, n)
        d2 = torch.cat([(c * c).sum(-1)[None], -2.0 * c.T, zeros])
        n1 = torch.cat([((c * N).sum(-1) + trM)[None], -N.T, zeros])
        Ms = M + M.transpose(-1, -2)
        u = torch.cat([torch.einsum("ni,nij,nj->n", c, M, c)[None], -torch.einsum("nij,nj->ni", Ms, c).T,
                       M.reshape(n, 9).T])
        return torch.stack([d2, n1, u], 1)

    @staticmethod
    def _far_fields(feats: torch.Tensor, p2: torch.Tensor, coef: torch.Tensor, r: torch.Tensor, beta: float):
        """Far-field solid angles and the far mask (both (m, n)) of n nodes at m points.

        ``feats`` (m, 13) are the point features [1, p, p⊗p], ``p2`` (m, 1) = |p|², ``coef`` (13, 3, n).
        """
        n = r.shape[0]
        R = feats @ coef.reshape(13, 3 * n)
        d2 = R[:, :n] + p2
        inv2 = 1.0 / d2.clamp_min(1e-12)
        omega = (R[:, n:2 * n] - 3.0 * R[:, 2 * n:] * inv2) * inv2.sqrt() * inv2
        return omega, d2 > (beta * r) ** 2

    def __call__(self, vertices: torch.Tensor, points: torch.Tensor, frame: torch.Tensor | None = None,
                 beta: float = 1.5, group: int = 384) -> torch.Tensor:
        """Winding numbers of the mesh posed at ``vertices`` at query points.

        Points are taken in groups of ``group`` consecutive points (give them in a spatially coherent
        order, see :func:`spatial_order`, for speed; any order gives the same result). A group is
        tested densely against the nodes three levels above the leaves (``mid``): far nodes give
        their far-field terms. The leaves of the mid nodes that are near some point of the group are
        then tested densely for the whole group (only where their mid node is near the point),
        far leaves giving far-field terms and near ones exact solid angles.

        Args:
            vertices: (T, V, 3) mesh vertex positions per frame (or (V, 3) for one frame).
            points: (P, 3) query points.
            frame: (P,) frame index of every point (all 0 when omitted).
            beta: opening criterion: a node is opened (a leaf summed exactly) when the point is
                closer than ``beta`` × its bounding radius. 1.5 keeps the error to a few hundredths,
                far below the 0.5 inside threshold (see the tests and the benchmark).
            group: points per dense block.

        Returns:
            (P,) winding numbers.
        """
        if vertices.ndim == 2:
            vertices = vertices[None]
        P = points.shape[0]
        w = points.new_zeros(P)
        if self.num_faces == 0 or P == 0:
            return w
        frame = torch.zeros(P, dtype=torch.int64) if frame is None else frame.long()
        origin = vertices.mean(1, keepdim=True)  # per-frame origin: keeps the float32 polynomials exact
        vertices = vertices - origin
        points = points - origin[frame, 0]
        levels = self.level_stats(vertices)
        k = min(3, self.depth)
        mid, kids = self.depth - k, 1 << k
        ar = torch.arange(kids)
        feats_all = torch.cat([torch.ones_like(points[:, :1]), points,
                               (points[:, :, None] * points[:, None, :]).reshape(-1, 9)], 1)
        p2_all = (points * points).sum(-1, keepdim=True)
        order = torch.argsort(frame, stable=True)
        counts = torch.bincount(frame, minlength=vertices.shape[0]).tolist()
        for t, idx in enumerate(torch.split(order, counts)):
            if idx.numel() == 0:
                continue
            mid_coef = self._coefficients(*(x[t] for x in levels[mid][:4]))
            mid_r = levels[mid][4][t]
            leaf_coef = self._coefficients(*(x[t] for x in levels[self.depth][:4]))
            leaf_r = levels[self.depth][4][t]
            tri = torch.cat([vertices[t][self.faces], vertices.new_zeros(1, 3, 3)])  # face F: degenerate
            for s in range(0, idx.shape[0], group):
                pid = idx[s:s + group]
                feats, p2 = feats_all[pid], p2_all[pid]
                om, far = self._far_fields(feats, p2, mid_coef, mid_r, beta)
                acc = torch.where(far, om, torch.zeros_like(om)).sum(1)
                sel = (~far).any(0).nonzero()[:, 0]  # mid nodes near some point of the group
                if sel.numel():
                    cols = (sel[:, None] * kids + ar).reshape(-1)
                    use = (~far[:, sel]).repeat_interleave(kids, dim=1)  # (m, cols): the point opened the mid node
                    om, lfar = self._far_fields(feats, p2, leaf_coef[:, :, cols], leaf_r[cols], beta)
                    acc += torch.where(lfar & use, om, torch.zeros_like(om)).sum(1)
                    near = (use & ~lfar).nonzero()
                    if near.numel():
                        i, leaf = near[:, 0], cols[near[:, 1]]
                        acc.index_add_(0, i, solid_angle_sums(points[pid[i]], tri[self.leaf_faces[leaf]]))
                w[pid] = acc
        return w / FOUR_PI


def spatial_order(points: torch.Tensor, leaf: int = 32) -> torch.Tensor:
    """A permutation of (P, 3) points that keeps neighbours together (recursive median splits)."""
    pts = torch.as_tensor(points, dtype=torch.float64).numpy()
    out: list[np.ndarray] = []
    stack = [np.arange(len(pts))]
    while stack:
        idx = stack.pop()
        if len(idx) <= leaf:
            out.append(idx)
            continue
        q = pts[idx]
        axis = int(np.argmax(q.max(0) - q.min(0)))
        part = np.argsort(q[:, axis], kind="stable")
        half = len(idx) // 2
        stack += [idx[part[half:]], idx[part[:half]]]  # left half popped first
    return torch.from_numpy(np.concatenate(out)) if out else torch.zeros(0, dtype=torch.int64)
