"""Bone and part tables of the canonical skeleton for semantically consistent sensors (SCS).

The paper (§3.2, Algorithm 1) casts sensor rays from "bones" ``b ∈ {0..17}`` but leaves the table
for a 22-joint skeleton open. Ours (the bone index is the row; a bone is named by its *driving*
joint, the parent joint of the segment, whose rotation moves it):

====  ==============  ===================  ==========  ==================================
 b    name            segment              part        association joints (skin weight)
====  ==============  ===================  ==========  ==================================
 0    Hips            Hips → Spine         torso       Hips, Spine
 1    Spine           Spine → Spine1       torso       Spine, Spine1
 2    Spine1          Spine1 → Spine2      torso       Spine1, Spine2
 3    Spine2          Spine2 → Neck        torso       Spine2, Neck
 4    LeftShoulder    LeftShoulder → LeftArm   torso   LeftShoulder, LeftArm
 5    RightShoulder   RightShoulder → RightArm torso   RightShoulder, RightArm
 6    Neck            Neck → Head          head        Neck, Head
 7    Head            Head → head top*     head        Head
 8    LeftArm         LeftArm → LeftForeArm    left_arm   LeftArm, LeftForeArm
 9    LeftForeArm     LeftForeArm → LeftHand   left_arm   LeftForeArm, LeftHand
 10   LeftHand        LeftHand → hand end*     left_arm   LeftHand
 11   RightArm        RightArm → RightForeArm  right_arm  RightArm, RightForeArm
 12   RightForeArm    RightForeArm → RightHand right_arm  RightForeArm, RightHand
 13   RightHand       RightHand → hand end*    right_arm  RightHand
 14   LeftUpLeg       LeftUpLeg → LeftLeg  left_leg    LeftUpLeg, LeftLeg
 15   LeftLeg         LeftLeg → LeftFoot   left_leg    LeftLeg, LeftFoot
 16   RightUpLeg      RightUpLeg → RightLeg    right_leg  RightUpLeg, RightLeg
 17   RightLeg        RightLeg → RightFoot     right_leg  RightLeg, RightFoot
====  ==============  ===================  ==========  ==================================

Parts: torso 6 bones, head 2, each arm 3, each leg 2 (the paper's interaction groups use exactly
these parts). The shoulder (clavicle) bones belong to the torso: their flesh is the upper chest and
the top of the shoulder, which the arms touch (hand on shoulder), and the arm part then starts at the
upper arm. The foot (LeftFoot → LeftToeBase) is left out: rays perpendicular to a foot bone mostly
hit the floor side of the sole, and the legs' 2 bones per side already make the paper's 18.

``*`` derived end points (no joint at the tip):

- head top = ``Head + h · d``, ``d`` the neck direction ``normalize(Head − Neck)`` and ``h`` the
  95th percentile of the extents ``(v − Head) · d`` of the head-dominated vertices (argmax weight =
  Head);
- hand end = ``Hand + h · d``, ``d`` the forearm direction ``normalize(Hand − ForeArm)`` and ``h``
  the 95th percentile of the hand-dominated vertices' extents along it (near the fingertips).

The 95th percentile rather than the maximum (:data:`END_QUANTILE`): a horn, an ear tip or a claw
otherwise stretches the bone out of the body and its l = .5/.75 rays start outside the mesh and miss
(measured, valid head + hand sensors of 48 with max → 95 %: Warrok 33 → 38, AJ 42 → 44, Man 40 → 42,
Mutant 44 → 46; no character lost any). A vertical head bone (world up instead of the neck) was
tried too: same totals within 2 sensors, so the paper-like neck direction stays.

When no vertex is dominated by the joint (Mutant's left hand is skinned to the forearm) the end is
the joint plus the parent segment's length along the parent direction.

Association ("the mesh linked to bone b", see :mod:`meshret.sensors.scs`): a hit triangle can belong
to bone ``b`` when its mean vertex skin weight on the association joints (above, plus the chain
neighbours of :func:`association_joints`) is at least a threshold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..skeleton import BODY_PARTS, CANONICAL_JOINTS, CANONICAL_PARENTS, JOINT_INDEX, PART_INDEX, children_of


@dataclass(frozen=True)
class Bone:
    """One sensor bone.

    Attributes:
        name: the bone's name (its driving joint for the built-in table).
        parent: driving joint name (ray origins start here at ``l = 0``).
        child: child joint name, or a derived end: ``"head_top"`` or ``"hand_end"``.
        part: body part name (one of :data:`meshret.skeleton.BODY_PARTS`).
        joints: joint names whose skin weight associates a triangle with the bone.
    """

    name: str
    parent: str
    child: str
    part: str
    joints: tuple[str, ...]

    def __post_init__(self):
        for j in (self.parent, *self.joints):
            if j not in JOINT_INDEX:
                raise ValueError(f"bone {self.name!r}: unknown joint {j!r}; joints are {CANONICAL_JOINTS}")
        if self.child not in JOINT_INDEX and self.child not in DERIVED_ENDS:
            raise ValueError(f"bone {self.name!r}: child {self.child!r} is neither a joint nor one of {DERIVED_ENDS}")
        if self.part not in PART_INDEX:
            raise ValueError(f"bone {self.name!r}: unknown part {self.part!r}; parts are {BODY_PARTS}")


DERIVED_ENDS = ("head_top", "hand_end")


def _b(parent, child, part, joints=None):
    joints = joints or ((parent, child) if child in JOINT_INDEX else (parent,))
    return Bone(parent, parent, child, part, tuple(joints))


BONES: tuple[Bone, ...] = (
    _b("Hips", "Spine", "torso"),
    _b("Spine", "Spine1", "torso"),
    _b("Spine1", "Spine2", "torso"),
    _b("Spine2", "Neck", "torso"),
    _b("LeftShoulder", "LeftArm", "torso"),
    _b("RightShoulder", "RightArm", "torso"),
    _b("Neck", "Head", "head"),
    _b("Head", "head_top", "head"),
    _b("LeftArm", "LeftForeArm", "left_arm"),
    _b("LeftForeArm", "LeftHand", "left_arm"),
    _b("LeftHand", "hand_end", "left_arm"),
    _b("RightArm", "RightForeArm", "right_arm"),
    _b("RightForeArm", "RightHand", "right_arm"),
    _b("RightHand", "hand_end", "right_arm"),
    _b("LeftUpLeg", "LeftLeg", "left_leg"),
    _b("LeftLeg", "LeftFoot", "left_leg"),
    _b("RightUpLeg", "RightLeg", "right_leg"),
    _b("RightLeg", "RightFoot", "right_leg"),
)
BONE_INDEX: dict[str, int] = {b.name: i for i, b in enumerate(BONES)}

def resolve_bones(bones=None) -> tuple[Bone, ...]:
    """A bone table from names of :data:`BONES`, :class:`Bone` objects or dicts (``None``: all 18)."""
    if bones is None:
        return BONES
    out = []
    for b in bones:
        if isinstance(b, Bone):
            out.append(b)
        elif isinstance(b, str):
            if b not in BONE_INDEX:
                from ..errors import ConfigError
                from ..registry import near_misses

                raise ConfigError(f"bones: unknown bone {b!r}{near_misses(b, BONE_INDEX)} (bones: {', '.join(BONE_INDEX)})")
            out.append(BONES[BONE_INDEX[b]])
        elif isinstance(b, dict):
            d = dict(b)
            d.setdefault("name", d.get("parent"))
            if "joints" not in d:
                d["joints"] = (d["parent"], d["child"]) if d["child"] in JOINT_INDEX else (d["parent"],)
            d["joints"] = tuple(d["joints"])
            out.append(Bone(**d))
        else:
            raise TypeError(f"bones: expected names, Bone objects or dicts, got {type(b).__name__}")
    return tuple(out)


#: Quantile of the dominated vertices' extent that places a derived end (robust to spikes: horns, ear tips).
END_QUANTILE = 0.95


def _derived_end(vertices: np.ndarray, dominant: np.ndarray, joint: int, before: int, rest: np.ndarray,
                 quantile: float = END_QUANTILE) -> np.ndarray:
    """End point ``joint + h·d`` past a joint that has no child.

    ``d = normalize(joint − before)`` (the parent segment's direction) and ``h`` the ``quantile`` of the
    extents ``(v − joint) · d`` of the vertices the joint dominates (the parent segment's length when
    there are none).
    """
    x = rest[joint]
    seg = x - rest[before]
    seg_len = max(float(np.linalg.norm(seg)), 1e-12)
    d = seg / seg_len
    mask = dominant == joint
    h = max(float(np.quantile((vertices[mask] - x) @ d, quantile)), 0.0) if mask.any() else 0.0
    if h <= 1e-6:
        h = seg_len
    return x + h * d


def dominant_joints(weights: torch.Tensor) -> np.ndarray:
    """(V,) index of each vertex's largest skin weight (numpy: torch's argmax over 22 columns is ~100x slower)."""
    return np.asarray(weights.detach().cpu().numpy()).argmax(axis=1)


def bone_endpoints(character, bones=None, dominant: np.ndarray | None = None) -> torch.Tensor:
    """(nb, 2, 3) rest start and end points of the bones, cm (derived ends from the mesh).

    ``dominant`` may pass precomputed :func:`dominant_joints` of the character.
    """
    bones = resolve_bones(bones)
    rest = character.skeleton.rest_positions.numpy().astype(np.float64)
    out = np.empty((len(bones), 2, 3))
    verts = None
    for i, b in enumerate(bones):
        p = JOINT_INDEX[b.parent]
        out[i, 0] = rest[p]
        if b.child in JOINT_INDEX:
            out[i, 1] = rest[JOINT_INDEX[b.child]]
        else:  # head_top / hand_end: along the parent segment (neck / forearm direction)
            if dominant is None:
                dominant = dominant_joints(character.weights)
            if verts is None:
                verts = character.vertices.detach().cpu().numpy().astype(np.float64)
            out[i, 1] = _derived_end(verts, dominant, p, character.skeleton.parents[p], rest)
    return torch.from_numpy(out).float()


def association_joints(bones=None, neighbours: bool = True) -> torch.Tensor:
    """(nb, 22) 0/1 joint mask per bone: its own joints, plus its chain neighbours when asked.

    The chain neighbours are the parent of the driving joint and the children of the child joint
    (one joint further at each end of the segment, never a sibling limb).
    """
    bones = resolve_bones(bones)
    m = torch.zeros(len(bones), len(CANONICAL_JOINTS))
    kids = children_of(CANONICAL_PARENTS)
    for i, b in enumerate(bones):
        for j in b.joints:
            m[i, JOINT_INDEX[j]] = 1.0
        if neighbours:
            p = CANONICAL_PARENTS[JOINT_INDEX[b.parent]]
            if p >= 0:
                m[i, p] = 1.0
            if b.child in JOINT_INDEX:
                for k in kids[JOINT_INDEX[b.child]]:
                    m[i, k] = 1.0
    return m


def bone_parts(bones=None) -> torch.Tensor:
    """(nb,) long part index of every bone."""
    return torch.tensor([PART_INDEX[b.part] for b in resolve_bones(bones)], dtype=torch.long)
