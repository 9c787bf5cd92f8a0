"""Semantically consistent sensors (paper §3.2, Algorithm 1): ray casting from the bones.

For every semantic coordinate ``(b, l, φ)`` of a layout, on the character's rest mesh:

- origin ``o = (1 − l) x_parent + l x_child`` (bone ends from :func:`~meshret.sensors.bones.bone_endpoints`);
- ``d_bone = normalize(x_child − x_parent)``; ``d_forward`` = the character's forward direction made
  perpendicular to ``d_bone`` (Gram-Schmidt); when the two are nearly parallel (|cos| > 0.95, a bone
  pointing forward such as a foot) the world up ``+Y`` is used instead, then ``−Z``;
- ``d_other = d_forward × d_bone``, ray direction ``n = cos φ d_forward + sin φ d_other``.

All rays of a layout are cast in one batched embree call (embreex, with trimesh's multi-hit loop, see
:class:`~meshret.sensors.raycast.EmbreeRays`) with every hit along each ray on the *whole* mesh. "The mesh linked to bone b" is then decided
per hit by :class:`Association` (the default rule, measured on the 10 shared Mixamo characters):

1. skin weight: the hit triangle's mean vertex weight on the bone's association joints is ≥ 0.1; the
   association joints are the bone's two joints plus its chain neighbours (the parent of the driving
   joint and the children of the child joint), because skin weight spills across joints (Warrok's
   clavicle flesh is weighted to Spine2, Mutant's left hand to the forearm);
2. no other limb: the triangle's dominant joint must not lie on a limb (an arm or a leg) other than the
   limbs of the bone's own association joints (a torso ray through the armpit that lands on the arm,
   or a thigh ray that crosses into the other thigh, is rejected);
3. own side: a sensor of a left (right) bone must lie on the left (right) of the midplane through the
   rest hips (``x · (up × forward)``), so a hip ray that crosses the pelvis is rejected;
4. exit: the ray leaves the surface there (face normal · ray direction > 0);

and the nearest accepted hit along the ray is the sensor. A ray with no accepted hit gives an invalid
sensor (zeros and ``valid = False``); never an exception.

Measured on the 10 shared Mixamo characters (valid of 288, ``paper`` layout; ``python
benchmarks/bench_sensors.py`` reprints it):

=============================================  ===  ===  ===  ===  ===  ===  ===  ===  ===  ===  ===
rule                                           AJ   BV   CG   Gob  Man  Mou  Mut  PM   SG   War  min
=============================================  ===  ===  ===  ===  ===  ===  ===  ===  ===  ===  ===
default (chain nbrs, 0.1, limb, side, exits)   272  276  267  266  264  264  272  270  280  264  264
strict: bone joints only, 0.1                  263  255  260  263  256  257  242  260  272  234  234
bone joints only, 0.05                         267  255  267  267  257  263  251  266  274  240  240
chain nbrs, 0.1, no checks                     276  280  272  274  266  272  276  274  282  268  266
chain nbrs, 0.2 + checks                       272  268  267  264  262  264  271  270  278  263  262
=============================================  ===  ===  ===  ===  ===  ===  ===  ===  ===  ===  ===

"No checks" counts more, but the extra sensors sit on the wrong body region: a thigh ray at l = 0
crossing into the other thigh (every character), torso side rays through the armpit landing on the
upper arm (AJ, Castle Guard, Goblin, Warrok), a neck ray at l = 0 on top of the shoulder 54 cm away
(Warrok). Keeping only exit hits (rule 4) changes the count by one (Goblin) and moves 0–50 sensors
per character from the inner face of a layered garment or a hair shell (an entering face, whose
outward normal points back at the bone) to the outer surface just behind it. The last accepted exit
instead of the first keeps the counts but moves 0–93 sensors per character outward by a median
2–6 cm and up to 20–37 cm onto a hood, a belt flap or hair; the first exit stays, as the paper's
first-hit ``ray_mesh_intersection``. What stays invalid: rays that leave the
body through a junction (the shoulder bone's downward rays run inside the torso to the hips, Spine2's
sideways rays at l ≥ .25 run into the arm), the thighs' inner rays at l = 0, and rays whose origin is
outside the mesh (between spread fingers at l = .75 of the hand: AJ, Man, Mutant, Warrok).

Sensor frame (rows ``[normal, tangent, bitangent]``, right handed): the normal is the outward surface
normal at the hit (barycentric interpolation of angle-weighted vertex normals computed over
position-welded vertices, so UV seams do not bend it; the face normal where that degenerates); the
tangent is ``d_bone`` projected onto the tangent plane, normalised; bitangent = normal × tangent.
Skin weights are the barycentric interpolation of the hit triangle's vertex weights, renormalised.

Results are cached per character (``character.digest()``), layout key, association rule and
:data:`VERSION`: in memory and on disk (``$MESHRET_CACHE`` or ``~/.cache/meshret/sensors``), as
``torch.save`` of plain tensors, written atomically.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch

from ..atomic import atomic_torch_save
from ..skeleton import BODY_PARTS, JOINT_PART, PART_INDEX
from .bones import association_joints, bone_endpoints, bone_parts
from .layouts import SensorLayout, as_layout
from .raycast import barycentric, clear_mesh_queries, mesh_query

VERSION = "scs-2"
"""Bump when extraction changes; part of the cache key."""

_LIMBS = ("left_arm", "right_arm", "left_leg", "right_leg")


@dataclass
class SensorSet:
    """The sensors of one character for one layout (rest pose).

    Attributes:
        points: (S, 3) float32 rest positions, cm (zeros where invalid).
        frames: (S, 3, 3) float32 rows ``[normal, tangent, bitangent]`` (zeros where invalid).
        valid: (S,) bool, the ray hit the bone's mesh.
        weights: (S, 22) float32 skin weights, rows sum to 1 (zeros where invalid).
        coords: (S, 3) float32 semantic coordinates ``(b, l, φ)``.
        part: (S,) long body part (index into :data:`meshret.skeleton.BODY_PARTS`).
        bone: (S,) long bone index (into the layout's bone table).
        layout: the layout's key.
    """

    points: torch.Tensor
    frames: torch.Tensor
    valid: torch.Tensor
    weights: torch.Tensor
    coords: torch.Tensor
    part: torch.Tensor
    bone: torch.Tensor
    layout: str = ""

    @property
    def num_sensors(self) -> int:
        return int(self.points.shape[0])

    @property
    def num_valid(self) -> int:
        return int(self.valid.sum())

    def as_tensor(self) -> torch.Tensor:
        """(S, 4, 3): ``[point; normal; tangent; bitangent]``, zeros for invalid sensors."""
        out = torch.cat([self.points[:, None, :], self.frames], dim=1)
        return out * self.valid[:, None, None].to(out.dtype)

    def to(self, device) -> "SensorSet":
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        return SensorSet(**{k: (v.to(device) if torch.is_tensor(v) else v) for k, v in kw.items()})

    def to_dict(self) -> dict:
        """Plain containers (tensors and a string) for caches and checkpoints."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: dict) -> "SensorSet":
        return cls(**{f.name: d[f.name] for f in fields(cls) if f.name in d})


@dataclass(frozen=True)
class Association:
    """Which ray hits belong to "the mesh linked to bone b" (see the module docstring).

    Args:
        threshold: minimum mean triangle weight on the association joints.
        neighbours: add the chain neighbours (parent of the driving joint, children of the child).
        limb_check: reject hits dominated by a limb joint of another limb.
        side_check: reject hits of left/right bones on the other side of the midplane.
        exits_only: only hits where the ray leaves the surface (face normal · ray > 0): the inner side of a
            layered garment or a hair shell is skipped for the outer surface just behind it.
        nearest: keep the nearest accepted hit (``False``: the farthest, the last exit).
    """

    threshold: float = 0.1
    neighbours: bool = True
    limb_check: bool = True
    side_check: bool = True
    exits_only: bool = True
    nearest: bool = True

    @property
    def key(self) -> str:
        return (f"t{self.threshold:g}{'n' if self.neighbours else ''}{'l' if self.limb_check else ''}"
                f"{'s' if self.side_check else ''}{'x' if self.exits_only else ''}{'' if self.nearest else 'f'}")


DEFAULT_ASSOCIATION = Association()


def sensor_rays(character, layout, ends: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Ray origins, unit directions and bone directions (each (S, 3) float64) of Algorithm 1.

    ``ends`` may pass precomputed (nb, 2, 3) :func:`~meshret.sensors.bones.bone_endpoints`.
    """
    layout = as_layout(layout)
    ends = (bone_endpoints(character, layout.bones) if ends is None else ends).double()  # (nb, 2, 3)
    c = layout.coords().double()
    b, l, phi = c[:, 0].long(), c[:, 1:2], c[:, 2:3]
    xp, xc = ends[b, 0], ends[b, 1]
    origin = (1 - l) * xp + l * xc
    d_bone = torch.nn.functional.normalize(xc - xp, dim=-1)
    fwd = character.forward.double().expand_as(d_bone)
    up = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64).expand_as(d_bone)
    back = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64).expand_as(d_bone)
    ref = torch.where(((fwd * d_bone).sum(-1, keepdim=True).abs() > 0.95), up, fwd)
    ref = torch.where(((ref * d_bone).sum(-1, keepdim=True).abs() > 0.95), back, ref)
    d_fwd = torch.nn.functional.normalize(ref - (ref * d_bone).sum(-1, keepdim=True) * d_bone, dim=-1)
    d_other = torch.linalg.cross(d_fwd, d_bone, dim=-1)
    direction = torch.cos(phi) * d_fwd + torch.sin(phi) * d_other
    return origin, direction, d_bone


def _lateral(forward: np.ndarray) -> np.ndarray:
    lat = np.cross([0.0, 1.0, 0.0], forward)
    return lat / max(np.linalg.norm(lat), 1e-12)


_JOINT_PART = np.array([PART_INDEX[p] for p in JOINT_PART])


def _allowed_parts(bones, assoc: np.ndarray) -> np.ndarray:
    """(nb, n_parts) bool: the parts whose skin a bone's sensor may land on (limb check)."""
    allowed = np.ones((len(bones), len(BODY_PARTS)), dtype=bool)
    limbs = [PART_INDEX[p] for p in _LIMBS]
    allowed[:, limbs] = False
    for i, b in enumerate(bones):
        allowed[i, PART_INDEX[b.part]] = True
        allowed[i, _JOINT_PART[assoc[i] > 0]] = True
    return allowed


def _extract(character, layout: SensorLayout, rule: Association) -> SensorSet:
    coords = layout.coords()
    S = coords.shape[0]
    bone = coords[:, 0].long()
    part = bone_parts(layout.bones)[bone]
    J = character.weights.shape[1]
    points, frames = np.zeros((S, 3)), np.zeros((S, 3, 3))
    weights, valid = np.zeros((S, J)), np.zeros(S, dtype=bool)

    def result():
        return SensorSet(points=torch.from_numpy(points).float(), frames=torch.from_numpy(frames).float(),
                         valid=torch.from_numpy(valid), weights=torch.from_numpy(weights).float(), coords=coords,
                         part=part, bone=bone, layout=layout.key)

    if S == 0 or character.faces.numel() == 0:
        return result()
    q = mesh_query(character)
    ends = bone_endpoints(character, layout.bones, dominant=q.dominant)
    origin, direction, d_bone = (x.numpy() for x in sensor_rays(character, layout, ends=ends))
    loc, iray, itri = q.cast(origin, direction)
    if len(iray) == 0:
        return result()
    loc, iray, itri = np.asarray(loc, dtype=np.float64), np.asarray(iray), np.asarray(itri)
    b_np = bone.numpy()
    hb = b_np[iray]
    tri_w = q.weights[q.faces[itri]].mean(1)  # (H, J)
    assoc = association_joints(layout.bones, rule.neighbours).numpy()
    good = (tri_w * assoc[hb]).sum(-1) >= rule.threshold
    if rule.exits_only:
        good &= (q.face_normals[itri] * direction[iray]).sum(-1) > 0
    if rule.limb_check:
        good &= _allowed_parts(layout.bones, assoc)[hb, _JOINT_PART[tri_w.argmax(-1)]]
    if rule.side_check:
        side = np.array([1.0 if b.part.startswith("left") else -1.0 if b.part.startswith("right") else 0.0
                         for b in layout.bones])
        s = (loc - character.rest_joints[0].numpy().astype(np.float64)) @ _lateral(character.forward.numpy().astype(np.float64))
        good &= side[hb] * s >= 0
    idx = np.nonzero(good)[0]
    if idx.size == 0:
        return result()
    dist = ((loc[idx] - origin[iray[idx]]) * direction[iray[idx]]).sum(-1)
    # nearest (or farthest) accepted hit per ray: sort by (ray, ±dist), take the first of each ray
    order = np.lexsort((dist if rule.nearest else -dist, iray[idx]))
    idx = idx[order]
    first = np.ones(idx.size, dtype=bool)
    first[1:] = iray[idx][1:] != iray[idx][:-1]
    hit = idx[first]
    rays, tris, pts = iray[hit], itri[hit], loc[hit]

    fv = q.faces[tris]  # (n, 3)
    bary = np.clip(barycentric(q.vertices[fv], pts), 0.0, None)
    bary /= np.maximum(bary.sum(-1, keepdims=True), 1e-12)
    w = (bary[..., None] * q.weights[fv]).sum(1)
    w /= np.maximum(w.sum(-1, keepdims=True), 1e-12)
    fn = q.face_normals[tris]
    normal = (bary[..., None] * q.vertex_normals[fv]).sum(1)
    nn = np.linalg.norm(normal, axis=-1)
    bad = (nn < 1e-6) | ((normal * fn).sum(-1) <= 0.1 * nn)  # smooth normal degenerate or folded: use the face's
    normal = np.where(bad[:, None], fn, normal)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    db = d_bone[rays]
    tangent = db - (db * normal).sum(-1, keepdims=True) * normal
    tn = np.linalg.norm(tangent, axis=-1, keepdims=True)
    degenerate = tn[:, 0] < 1e-6
    if degenerate.any():  # normal along the bone: take a tangent-plane direction from the ray instead
        alt = np.cross(direction[rays], normal)
        tangent = np.where(degenerate[:, None], alt, tangent)
        tn = np.linalg.norm(tangent, axis=-1, keepdims=True)
    tangent /= np.maximum(tn, 1e-20)
    bitangent = np.cross(normal, tangent)

    points[rays] = pts
    frames[rays] = np.stack([normal, tangent, bitangent], axis=1)
    weights[rays] = w
    valid[rays] = True
    return result()


# ----------------------------------------------------------------------------------------------------
# caching

_MEMORY: dict[str, SensorSet] = {}


def cache_dir() -> Path:
    """Folder of the on-disk sensor cache: ``$MESHRET_CACHE`` or ``~/.cache/meshret/sensors``."""
    env = os.environ.get("MESHRET_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "meshret" / "sensors"


def clear_memory_cache() -> None:
    _MEMORY.clear()
    clear_mesh_queries()


def _cache_key(character, layout: SensorLayout, rule: Association) -> str:
    return f"{character.digest()}-{layout.key}-{rule.key}-{VERSION}"


def _load_disk(path: Path) -> SensorSet | None:
    try:
        d = torch.load(path, weights_only=True)
        return SensorSet.from_dict(d)
    except Exception:  # a corrupt or foreign file: recompute and overwrite
        return None


def _save_disk(path: Path, sensors: SensorSet) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_torch_save(sensors.to_dict(), path)
    except OSError as exc:  # a read-only home must not stop training
        warnings.warn(f"could not write the sensor cache {path}: {exc}", stacklevel=3)


def extract_sensors(character, layout="paper", *, association: Association = DEFAULT_ASSOCIATION,
                    cache: bool | str = True) -> SensorSet:
    """Semantically consistent sensors of a character.

    Args:
        character: a :class:`meshret.character.Character` (rest pose).
        layout: a :class:`~meshret.sensors.layouts.SensorLayout`, a registered name or a ``{type: ...}`` node.
        association: the bone/sub-mesh association rule (default: see the module docstring).
        cache: ``True`` (memory and disk), ``"memory"`` or ``False``.

    Returns:
        A :class:`SensorSet` (shared with the cache: do not modify its tensors in place).
    """
    layout = as_layout(layout)
    key = _cache_key(character, layout, association)
    if cache and key in _MEMORY:
        return _MEMORY[key]
    path = cache_dir() / f"{key}.pt"
    sensors = _load_disk(path) if cache is True and path.exists() else None
    if sensors is None:
        sensors = _extract(character, layout, association)
        if cache is True:
            _save_disk(path, sensors)
    if cache:
        _MEMORY[key] = sensors
    return sensors
