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
  largest extent ``(v − Head) · d`` of the head-dominated vertices (argmax weight = Head);
- hand end = ``Hand + h · d``, ``d`` the forearm direction ``normalize(Hand − ForeArm)`` and ``h``
  the largest extent of the hand-dominated vertices along it (fingertips).

When no vertex is dominated by the joint (a stripped mesh) the end is the joint plus the parent
segment's length along ``d``.

Association ("the mesh linked to bone b", see :mod:`meshret.sensors.scs`): a triangle belongs to bone
``b`` when its mean vertex skin weight on the association joints (above, plus the neighbour joints
of :data:`NEIGHBOURS`) is at least a threshold.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..skeleton import BODY_PARTS, CANONICAL_JOINTS, JOINT_INDEX, PART_INDEX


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

#: Extra association joints of each bone (its skeletal neighbours whose weight spills onto the bone's
#: flesh). See :mod:`meshret.sensors.scs` for the measurement that chose this rule.
NEIGHBOURS: dict[str, tuple[str, ...]] = {}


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


def _derived_end(vertices, weights, joint: int, before: int, rest: torch.Tensor) -> torch.Tensor:
    """End point ``joint + h·d`` with ``d = normalize(joint − before)``, ``h`` the dominated vertices' extent."""
    x = rest[joint]
    seg = x - rest[before]
    d = torch.nn.functional.normalize(seg, dim=0)
    mask = weights.argmax(dim=1) == joint
    if int(mask.sum()) > 0:
        h = float(((vertices[mask] - x) @ d).max().clamp(min=0))
    else:
        h = 0.0
    if h <= 1e-6:
        h = float(seg.norm())
    return x + h * d


def bone_endpoints(character, bones=None) -> torch.Tensor:
    """(nb, 2, 3) rest start and end points of the bones, cm (derived ends from the mesh)."""
    bones = resolve_bones(bones)
    rest = character.skeleton.rest_positions
    verts, w = character.vertices, character.weights
    out = torch.empty(len(bones), 2, 3)
    for i, b in enumerate(bones):
        p = JOINT_INDEX[b.parent]
        out[i, 0] = rest[p]
        if b.child in JOINT_INDEX:
            out[i, 1] = rest[JOINT_INDEX[b.child]]
        elif b.child == "head_top":
            out[i, 1] = _derived_end(verts, w, p, JOINT_INDEX["Neck"] if b.parent == "Head" else
                                     character.skeleton.parents[p], rest)
        else:  # hand_end: along the forearm (the driving joint's parent segment)
            out[i, 1] = _derived_end(verts, w, p, character.skeleton.parents[p], rest)
    return out


def association_matrix(bones=None, neighbours: bool = True) -> torch.Tensor:
    """(nb, 22) 0/1 matrix: the joints whose skin weight associates a triangle with each bone."""
    bones = resolve_bones(bones)
    m = torch.zeros(len(bones), len(CANONICAL_JOINTS))
    for i, b in enumerate(bones):
        names = list(b.joints) + (list(NEIGHBOURS.get(b.name, ())) if neighbours else [])
        for j in names:
            m[i, JOINT_INDEX[j]] = 1.0
    return m


def bone_parts(bones=None) -> torch.Tensor:
    """(nb,) long part index of every bone."""
    return torch.tensor([PART_INDEX[b.part] for b in resolve_bones(bones)], dtype=torch.long)
