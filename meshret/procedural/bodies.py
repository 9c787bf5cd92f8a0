"""Procedural skinned characters: interpretable body shapes, canonical skeletons, smooth watertight meshes.

A :class:`BodyShape` (height, head size, leg/arm ratios, widths, limb thickness, belly, chest, neck)
gives a canonical 22-joint T-pose skeleton (:func:`make_skeleton`, Mixamo-like proportions, cm, Y up,
facing +Z, the character's left at +X, feet on y = 0) and a skinned character
(:func:`make_character`):

* the body is one signed-distance field, a smooth union (polynomial smooth minimum) of primitives
  around the bones: the torso a loft of elliptical sections whose front depth carries the belly and
  chest, closed by a pelvis ellipsoid and a shoulder-girdle capsule; the neck a round cone, the head
  and jaw ellipsoids; limbs tapered round cones (plus a calf); hands a flattened rounded-box palm,
  a flattened ellipsoid for the fingers and a thumb; feet rounded boxes pointing +Z. It is evaluated
  on a regular grid only near each primitive (see :mod:`meshret.procedural.sdf`), meshed with marching
  cubes and cleaned with trimesh (largest component, outward normals, light Taubin smoothing): one
  watertight surface;
* the union is structured so that limbs never blend with each other: ``body = min over limbs of
  smin(core, limb, k_limb)`` with ``core = smin(torso, head)``, a small ``k`` at the shoulders (the
  arm is not fused with the torso along its length) and left and right legs that meet only through
  the pelvis (they are separate below the crotch);
* skin weights come from distances to the bone segments, ``w ∝ d^-p`` over the bones of the vertex's
  own body region (torso, neck, skull, each arm, each hand, each leg; :data:`REGIONS`), the region
  being the primitives that dominate the field there, softened across the seams so that the weights
  are continuous (so an arm's bones never reach the torso beyond the shoulder seam); at most 4
  influences per vertex; a bone
  from joint ``j`` to its child is driven by ``j`` (upper arm -> LeftArm, forearm -> LeftForeArm,
  hand -> LeftHand, thigh -> LeftUpLeg, shin -> LeftLeg, foot -> LeftFoot, toes -> LeftToeBase,
  neck -> Neck, head -> Head, shoulder top and the root of the upper arm -> LeftShoulder, chest ->
  Spine2, belly -> Spine/Spine1, pelvis -> Hips). Rows sum to 1; the part labels are derived from
  the weights by :func:`meshret.character.default_parts` as for every other character.

:func:`make_population` builds a varied set (the presets, then random shapes) for datasets.

The shape parameters and presets are :mod:`meshret.procedural.shapes`, the joints and primitives of a
shape :mod:`meshret.procedural.layout`; this module unions, meshes and skins them.
"""

from __future__ import annotations

import numpy as np

from ..character import Character
from ..errors import InvalidValueError
from ..skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS, JOINT_INDEX, Skeleton
from .layout import _K_TORSO, BodyLayout, body_layout, make_skeleton
from .sdf import GridField, group_sdf, smin_banded
from .shapes import PRESETS, BodyShape, population_shapes

__all__ = ["BodyShape", "PRESETS", "make_skeleton", "make_character", "make_population", "body_layout",
           "population_shapes", "REGIONS"]


# --------------------------------------------------------------------------------------------------
# Skin weights: regions and the inverse-distance rule
# --------------------------------------------------------------------------------------------------

#: Skinning regions: name -> (primitive group, slice of the group's primitives, joints its vertices
#: may be weighted to, seam width in units of the average height). A vertex belongs to the region
#: whose primitives dominate the field there, softly across a seam of the given width. The arms take
#: their clavicle too (the root of the upper arm follows it, as a deltoid does, and folds less into
#: the torso when the arm comes down or across), and the hands are regions of their own (the palm is
#: rigid up to a narrow wrist seam, so a flat hand on the body does not sink in at the heel).
REGIONS: dict[str, tuple[str, slice, tuple[str, ...], float]] = {
    "torso": ("torso", slice(None), ("Hips", "Spine", "Spine1", "Spine2", "Neck", "LeftShoulder", "RightShoulder"),
              0.02),
    "neck": ("head", slice(0, 1), ("Neck",), 0.015),
    "skull": ("head", slice(1, None), ("Head",), 0.015),
    "left_arm": ("left_arm", slice(0, 2), ("LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand"), 0.014),
    "right_arm": ("right_arm", slice(0, 2), ("RightShoulder", "RightArm", "RightForeArm", "RightHand"), 0.014),
    "left_hand": ("left_arm", slice(2, None), ("LeftHand",), 0.01),
    "right_hand": ("right_arm", slice(2, None), ("RightHand",), 0.01),
    "left_leg": ("left_leg", slice(None), ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase"), 0.025),
    "right_leg": ("right_leg", slice(None), ("RightUpLeg", "RightLeg", "RightFoot", "RightToeBase"), 0.025),
}
#: Exponent of the inverse-distance skin weights.
_WEIGHT_POWER = 8.0
#: Influences kept per vertex.
_MAX_INFLUENCES = 4


# --------------------------------------------------------------------------------------------------
# Meshing
# --------------------------------------------------------------------------------------------------


def _body_field(lay: BodyLayout, spacing: float):
    """The body SDF on a grid; returns (values, origin) with ``values`` (nx, ny, nz)."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for lst in lay.groups.values():
        for prim, _ in lst:
            a, b = prim.bounds()
            lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    kmax = max([_K_TORSO * lay.scale, lay.core_k, *lay.limb_k.values()])
    band = 1.1 * kmax + 2 * spacing
    pad = 3 * spacing + 0.05 * lay.scale
    origin = lo - pad
    shape = np.ceil((hi + pad - origin) / spacing).astype(int) + 1
    fields = {}
    for name, lst in lay.groups.items():
        f = GridField(origin, shape, spacing, band)
        for prim, k in lst:
            f.add(prim, k)
        fields[name] = f.values
    core = smin_banded(fields["torso"], fields["head"], lay.core_k, band)
    body = None
    leg_k = np.interp(origin[1] + spacing * np.arange(shape[1]), *lay.leg_k)[None, :, None]
    for name, k in lay.limb_k.items():
        if name.endswith("_leg"):
            k = leg_k
        part = smin_banded(core, fields[name], k, band)
        body = part if body is None else np.minimum(body, part)
    body[body == 0.0] = 1e-9  # no vertex exactly on a grid point (degenerate triangles)
    return body, origin


def _mesh(lay: BodyLayout, spacing: float, smooth_iterations: int):
    import trimesh
    from skimage.measure import marching_cubes

    values, origin = _body_field(lay, spacing)
    verts, faces, _, _ = marching_cubes(values.astype(np.float32), level=0.0, spacing=(spacing,) * 3,
                                        allow_degenerate=False)
    mesh = trimesh.Trimesh(verts.astype(np.float64) + origin, faces.astype(np.int64), process=True)
    parts = mesh.split(only_watertight=False)
    if len(parts) > 1:
        parts = sorted(parts, key=lambda m: len(m.vertices), reverse=True)
        if len(parts[1].vertices) > 0.01 * len(parts[0].vertices):  # a limb came off: a layout bug
            raise RuntimeError(f"procedural body fell apart into {len(parts)} pieces of "
                               f"{[len(m.vertices) for m in parts]} vertices")
        mesh = parts[0]
    if smooth_iterations > 0:
        trimesh.smoothing.filter_taubin(mesh, lamb=0.5, nu=-0.53, iterations=smooth_iterations)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


# --------------------------------------------------------------------------------------------------
# Skin weights
# --------------------------------------------------------------------------------------------------


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _skin_weights(lay: BodyLayout, verts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(V, 22) weights and (V,) dominant region index (into :data:`REGIONS`)."""
    V = verts.shape[0]
    nj = len(CANONICAL_JOINTS)
    # distance of every vertex to every joint's weighting segments (min over a joint's segments)
    dist = np.full((V, nj), np.inf)
    for j, a, b in lay.segments:
        dist[:, j] = np.minimum(dist[:, j], _segment_distance(verts, a, b))
    eps = 1e-3 * lay.scale
    region_names = list(REGIONS)
    # per-region weights over the region's joints
    reg_w = np.zeros((len(region_names), V, nj))
    for r, name in enumerate(region_names):
        idx = [JOINT_INDEX[n] for n in REGIONS[name][2]]
        d = dist[:, idx] + eps
        w = (d.min(axis=1, keepdims=True) / d) ** _WEIGHT_POWER
        reg_w[r][:, idx] = w / w.sum(axis=1, keepdims=True)
    # soft region membership from the distances to each region's primitives
    gd = []
    for name in region_names:
        group, sl, _, _ = REGIONS[name]
        prims = lay.groups[group][sl]
        gd.append(group_sdf([p for p, _ in prims], [k for _, k in prims], verts))
    gd = np.stack(gd, axis=1)  # (V, R)
    seam = np.array([REGIONS[n][3] for n in region_names]) * lay.scale
    rho = np.maximum(0.0, 1.0 - (gd - gd.min(axis=1, keepdims=True)) / seam) ** 2
    rho /= rho.sum(axis=1, keepdims=True)
    W = np.einsum("vr,rvj->vj", rho, reg_w)
    # keep the strongest influences
    if _MAX_INFLUENCES < nj:
        cut = -np.sort(-W, axis=1)[:, _MAX_INFLUENCES - 1: _MAX_INFLUENCES]
        W = np.where(W >= cut, W, 0.0)
    W[W < 1e-4] = 0.0
    W /= W.sum(axis=1, keepdims=True)
    W = W.astype(np.float32)
    W /= W.sum(axis=1, keepdims=True)
    return W, gd.argmin(axis=1)


# --------------------------------------------------------------------------------------------------
# Public builders
# --------------------------------------------------------------------------------------------------

#: Default grid resolution: voxels per body height.
DEFAULT_RESOLUTION = 100
#: With ``resolution=None`` a mesh whose vertex count falls outside this range is remeshed with the
#: voxel rescaled to aim at ``_TARGET_VERTICES``.
_VERTEX_RANGE, _TARGET_VERTICES = (4000, 13000), 8500


def make_character(shape: BodyShape | str | None = None, seed: int | None = 0, name: str | None = None,
                   resolution: int | None = None, smooth_iterations: int = 4) -> Character:
    """A skinned procedural character.

    Args:
        shape: a :class:`BodyShape`, a preset name, or ``None`` (average).
        seed: small secondary variations of the mesh (see :func:`body_layout`); the skeleton is
            :func:`make_skeleton` of ``shape`` whatever the seed. ``None``: none.
        name: character name (default ``"proc_<seed>"``).
        resolution: marching-cubes voxels per body height (the voxel is ``height_cm / resolution``).
            ``None`` (default): 100, and if that mesh has fewer than 4k or more than 13k vertices
            (extreme shapes) it is remeshed with the voxel rescaled to aim at about 8.5k; in practice
            every shape lands in 4k-13k vertices.
        smooth_iterations: Taubin smoothing passes after meshing (0 to keep the raw surface).

    Returns:
        A :class:`~meshret.character.Character` with one watertight mesh, (V, 22) weights and part
        labels derived from them.
    """
    if shape is None:
        shape = BodyShape()
    elif isinstance(shape, str):
        shape = BodyShape.preset(shape)
    if resolution is not None and resolution < 40:
        raise InvalidValueError(f"resolution {resolution} is too coarse; use at least 40 voxels per height")
    lay = body_layout(shape, seed)
    spacing = shape.height_cm / (resolution or DEFAULT_RESOLUTION)
    mesh = _mesh(lay, spacing, smooth_iterations)
    n = len(mesh.vertices)
    if resolution is None and not _VERTEX_RANGE[0] <= n <= _VERTEX_RANGE[1]:
        mesh = _mesh(lay, spacing * float(np.sqrt(n / _TARGET_VERTICES)), smooth_iterations)
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    weights, _ = _skin_weights(lay, verts)
    skel = Skeleton.from_rest_positions(CANONICAL_JOINTS, CANONICAL_PARENTS,
                                        body_layout(shape).joints.astype(np.float32))
    return Character(
        name=name or f"proc_{seed if seed is not None else 'x'}",
        vertices=verts.astype(np.float32),
        faces=np.asarray(mesh.faces, dtype=np.int64),
        skeleton=skel,
        weights=weights,
        parts=None,
        forward=np.array([0.0, 0.0, 1.0], dtype=np.float32),
        source="procedural",
    )


def make_population(n: int, seed: int = 0, resolution: int | None = None) -> list[Character]:
    """``n`` characters spanning the presets and random shapes, named ``proc_000_obese`` etc.

    Deterministic given ``seed``; with ``seed == 0`` the first eight are the exact presets (the
    tallest and shortest possibly re-scaled, see :func:`population_shapes`).
    """
    chars = []
    for i, (style, shape) in enumerate(population_shapes(n, seed)):
        chars.append(make_character(shape, seed=seed * 1000 + i, name=f"proc_{i:03d}_{style}",
                                    resolution=resolution))
    return chars
