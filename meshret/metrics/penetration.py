"""Penetration (paper appendix B): the share of arm vertices inside the rest of the body, per frame.

Arm vertices are those labelled ``left_arm`` or ``right_arm`` (hands included). The body is the
sub-mesh of the faces whose three vertices are all non-arm (torso, head, legs).

Inside test — generalized winding number, ``w > 0.5``. The Mixamo meshes are not watertight
(Mousey: four components, 32 boundary edges), and cutting the arms off leaves the body open at
both shoulders, so ray parity is unreliable: a ray that leaves through a hole flips the answer,
and which rays do depends on the direction chosen. The winding number (Jacobson et al. 2013), the
signed solid angle of the body surface at the point over 4π (van Oosterom–Strackee per triangle),
depends on the geometry only: it is exactly 1 inside and 0 outside a closed surface, split
vertices, overlapping shells and non-manifold edges change nothing, and a hole only moves it away
from 0 / 1 near the hole, so thresholding at 0.5 is right everywhere except right at a hole.
The two holes we make ourselves are closed: every body boundary edge shared with a removed
(arm-touching) face gets a cap triangle to an apex at the centroid of its side's cut vertices
(posed per frame), oriented as the face it replaces. Without the caps the first arm rings beyond
the shoulder seam sit near the rim of a hole, where ``w`` climbs towards 0.5 (Mousey's T-pose: up
to 0.26 uncapped, 0.011 capped); with them they are outside a closed surface. The caps need no
ordering of the cut loops: the fan triangles of one loop share their spokes pairwise, so they
close any number of loops.

Speed: :class:`~meshret.metrics.winding.WindingTree` (the far-field expansion of Barill et al.
2018 over a balanced tree of leaves of 8 triangles, exact solid angles only for the leaves within
1.5 leaf radii of a point), batched over frames, arm vertices evaluated in spatially coherent
groups. Mousey (6109 vertices, 2562 arm vertices, 7054 body + cap triangles), Angry clip:
~17-19 ms/frame on this 2-core CPU (``benchmarks/bench_penetration.py``), against ~600 ms/frame for
brute-force winding numbers, with the same inside/outside answer at every vertex checked.
Every arm vertex is evaluated. A distance band (``band``, off by default) can skip the vertices
far from every body vertex, but finding them (cdist) costs about as much as evaluating them with
the tree, and the band misses deep penetrations: on Angry the deepest penetrating vertex is
13.9 cm (2.7 arm radii) from every body vertex, and a 2-radius band lowers the mean ratio from
0.510 to 0.508 (every 50th frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..skeleton import ARM_PARTS
from .winding import WindingTree, spatial_order


@dataclass
class BodySplit:
    """The arm / body split of one mesh topology, with the capped body surface and its tree.

    Attributes:
        arm: (V,) bool, arm vertices (hands included).
        arm_index: (A,) indices of the arm vertices, in a spatially coherent order (the winding tree
            evaluates neighbouring points together).
        body_index: (B,) indices of the vertices of body faces (for depths).
        faces: (Fb + Fc, 3) body faces then cap faces; cap apex ``k`` is vertex ``V + k``.
        apex_groups: one (n_k,) index tensor per apex: its position is their mean.
        num_cap_faces: ``Fc``.
        tree: the winding-number tree over ``faces``.
    """

    arm: torch.Tensor
    arm_index: torch.Tensor
    body_index: torch.Tensor
    faces: torch.Tensor
    apex_groups: list[torch.Tensor]
    num_cap_faces: int
    tree: WindingTree

    def extend(self, posed: torch.Tensor) -> torch.Tensor:
        """(T, V, 3) -> (T, V + n_apex, 3): the posed vertices followed by the cap apexes."""
        if not self.apex_groups:
            return posed
        apex = torch.stack([posed[:, g].mean(1) for g in self.apex_groups], 1)
        return torch.cat([posed, apex], 1)


def _weld(vertices: np.ndarray, tol: float = 1e-3) -> np.ndarray:
    """Map every vertex to one representative of the vertices at the same position (within tol cm)."""
    key = np.round(vertices / tol).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return first[inverse.reshape(-1)]


def split_body(faces: torch.Tensor, parts: torch.Tensor, reference_vertices: torch.Tensor,
               cap: bool = True, leaf_size: int = 8) -> BodySplit:
    """Split a mesh into arm vertices and the capped body surface (see the module docstring).

    Args:
        faces: (F, 3); parts: (V,) labels into :data:`meshret.skeleton.BODY_PARTS`.
        reference_vertices: (V, 3) rest (or any) pose, for welding split vertices and building the tree.
        cap: close the shoulder cuts with apex fans.
    """
    faces = torch.as_tensor(faces, dtype=torch.int64)
    parts = torch.as_tensor(parts, dtype=torch.int64)
    ref = torch.as_tensor(reference_vertices, dtype=torch.float32)
    V = parts.shape[0]
    arm = torch.zeros(V, dtype=torch.bool)
    for p in ARM_PARTS:
        arm |= parts == p
    touches = arm[faces].any(1)
    body = faces[~touches]
    caps, groups = [], []
    if cap and body.numel() and touches.any():
        f = faces.numpy()
        weld = _weld(ref.numpy().astype(np.float64))
        wf = weld[f]
        removed, kept = wf[touches.numpy()], wf[~touches.numpy()]
        # side of every removed face: the arm part of its first arm vertex
        rf = f[touches.numpy()]
        rarm = arm.numpy()[rf]
        side = parts.numpy()[rf[np.arange(len(rf)), rarm.argmax(1)]]
        e_removed = np.concatenate([removed[:, [0, 1]], removed[:, [1, 2]], removed[:, [2, 0]]])
        s_removed = np.tile(side, 3)
        e_body = np.concatenate([body.numpy()[:, [0, 1]], body.numpy()[:, [1, 2]], body.numpy()[:, [2, 0]]])
        we_body = np.concatenate([kept[:, [0, 1]], kept[:, [1, 2]], kept[:, [2, 0]]])
        n = V + 1
        key_removed = e_removed[:, 0] * n + e_removed[:, 1]
        order = np.argsort(key_removed)
        reverse = we_body[:, 1] * n + we_body[:, 0]  # a body edge a->b is cut where a removed face has b->a
        pos = np.clip(np.searchsorted(key_removed[order], reverse), 0, len(order) - 1)
        hit = key_removed[order][pos] == reverse
        cut, cut_side = e_body[hit], s_removed[order][pos[hit]]
        for p in ARM_PARTS:
            sel = cut[cut_side == p]
            if len(sel) == 0:
                continue
            apex = V + len(groups)
            groups.append(torch.from_numpy(np.unique(sel)))
            caps.append(torch.from_numpy(np.stack([sel[:, 1], sel[:, 0], np.full(len(sel), apex)], 1)))
    cap_faces = torch.cat(caps) if caps else faces.new_zeros(0, 3)
    all_faces = torch.cat([body, cap_faces])
    arm_index = arm.nonzero()[:, 0]
    arm_index = arm_index[spatial_order(ref[arm_index])]
    split = BodySplit(arm, arm_index, torch.unique(body), all_faces, groups, int(cap_faces.shape[0]),
                      None)  # type: ignore[arg-type]
    split.tree = WindingTree(all_faces, split.extend(ref[None])[0], leaf_size=leaf_size)
    return split


_CACHE: dict[tuple, BodySplit] = {}


def _cached_split(faces, parts, reference_vertices) -> BodySplit:
    f = torch.as_tensor(faces, dtype=torch.int64)
    p = torch.as_tensor(parts, dtype=torch.int64)
    key = (f.shape[0], p.shape[0], hash(f.numpy().tobytes()), hash(p.numpy().tobytes()))
    if key not in _CACHE:
        if len(_CACHE) > 16:
            _CACHE.clear()
        _CACHE[key] = split_body(f, p, reference_vertices)
    return _CACHE[key]


@dataclass
class PenetrationResult:
    """Per-frame penetration of the arms into the body.

    Attributes:
        mask: (T, V) bool, arm vertices inside the body (never True for non-arm vertices).
        ratio: (T,) penetrated arm vertices / arm vertices.
        winding: (T, A) winding numbers of the arm vertices (``split.arm_index`` order).
        depth: (T, V) signed depth estimate, cm: for arm vertices the distance to the nearest body
            vertex, positive inside, negative outside (the clearance); 0 for non-arm vertices.
            ``None`` unless asked for.
    """

    mask: torch.Tensor
    ratio: torch.Tensor
    winding: torch.Tensor
    depth: torch.Tensor | None = None


def _nearest_distance(points: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """(P, 3), (Q, 3) -> (P,) distance from every point to its nearest target (k-d tree)."""
    from scipy.spatial import cKDTree

    d, _ = cKDTree(targets.detach().cpu().numpy()).query(points.detach().cpu().numpy())
    return torch.as_tensor(d, dtype=points.dtype)


def penetration(posed: torch.Tensor, faces: torch.Tensor, parts: torch.Tensor, arm_radius: float | None = None, *,
                split: BodySplit | None = None, band: float | None = None, beta: float = 1.5,
                frames_per_step: int = 16, with_depth: bool = False) -> PenetrationResult:
    """Arm-into-body penetration of posed meshes.

    Args:
        posed: (T, V, 3) posed vertices, cm (or (V, 3) for one frame).
        faces: (F, 3) triangles; parts: (V,) body-part labels.
        arm_radius: the character's arm radius, cm (only used with ``band``).
        split: a prepared :func:`split_body` (built from ``posed[0]`` and cached when omitted).
        band: if given, arm vertices farther than ``band × arm_radius`` from every body vertex are
            taken as outside without evaluation (faster on clips with free arms, misses penetrations
            deeper than the band).
        beta: winding-tree opening criterion.
        frames_per_step: frames evaluated together.
        with_depth: also compute the signed depth estimate.
    """
    posed = torch.as_tensor(posed).detach().float().cpu()  # evaluated on the CPU
    if posed.ndim == 2:
        posed = posed[None]
    T, V = posed.shape[:2]
    if split is None:
        split = _cached_split(faces, parts, posed[0])
    aidx = split.arm_index
    A = aidx.shape[0]
    winding = posed.new_zeros(T, A)
    if band is not None and arm_radius is None:
        raise ValueError("penetration: band needs the arm radius")
    with torch.no_grad():
        for s in range(0, T, frames_per_step):
            X = posed[s:s + frames_per_step]
            n = X.shape[0]
            pts = X[:, aidx].reshape(-1, 3)
            frame = torch.arange(n).repeat_interleave(A)
            sel = torch.ones(n * A, dtype=torch.bool)
            if band is not None:
                near = [torch.cdist(X[t, aidx], X[t, split.body_index]).amin(1) < band * arm_radius for t in range(n)]
                sel = torch.cat(near)
            w = torch.zeros(n * A)
            if sel.any():
                w[sel] = split.tree(split.extend(X), pts[sel], frame[sel], beta=beta)
            winding[s:s + n] = w.reshape(n, A)
    inside = winding > 0.5
    mask = torch.zeros(T, V, dtype=torch.bool)
    mask[:, aidx] = inside
    ratio = inside.float().mean(1) if A else posed.new_zeros(T)
    depth = None
    if with_depth:
        depth = posed.new_zeros(T, V)
        for t in range(T):
            d = _nearest_distance(posed[t, aidx], posed[t, split.body_index])
            depth[t, aidx] = torch.where(inside[t], d, -d)
    return PenetrationResult(mask, ratio, winding, depth)


def motion_penetration(character, motion, step: int = 1, **kwargs) -> tuple[torch.Tensor, PenetrationResult]:
    """``motion`` posed on ``character`` every ``step``-th frame and measured with :func:`penetration`
    (the character's own arm radius); returns (F,) frame indices and the result over those frames."""
    from .posing import pose_vertices

    frames = torch.arange(0, motion.num_frames, max(1, int(step)))
    posed = pose_vertices(character, motion.matrices()[frames], motion.root[frames])
    return frames, penetration(posed, character.faces, character.parts, character.arm_radius, **kwargs)


def penetration_mask(posed, faces, parts, arm_radius=None, **kwargs) -> torch.Tensor:
    """(T, V) bool: arm vertices inside the body; see :func:`penetration`."""
    return penetration(posed, faces, parts, arm_radius, **kwargs).mask


def penetration_ratio(posed, faces, parts, arm_radius=None, **kwargs) -> torch.Tensor:
    """(T,) penetrated arm vertices over all arm vertices, per frame; see :func:`penetration`."""
    return penetration(posed, faces, parts, arm_radius, **kwargs).ratio
