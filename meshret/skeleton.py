"""The canonical 22-joint skeleton and the :class:`Skeleton` record.

Units are centimetres, Y up, characters face +Z, as Mixamo. The canonical joint order is the
order of the R2ET Mixamo ``.npz`` files, so those load without reordering.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

CANONICAL_JOINTS: tuple[str, ...] = (
    "Hips", "Spine", "Spine1", "Spine2", "Neck", "Head",
    "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
    "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand",
)
CANONICAL_PARENTS: tuple[int, ...] = (
    -1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 0, 10, 11, 12, 3, 14, 15, 16, 3, 18, 19, 20,
)
NUM_JOINTS = len(CANONICAL_JOINTS)
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(CANONICAL_JOINTS)}

#: End effectors used by the end-effector loss (global rotations kept): hands, feet, head.
END_EFFECTORS: tuple[str, ...] = ("LeftHand", "RightHand", "LeftFoot", "RightFoot", "Head")

#: Body parts of the paper's interaction groups, by integer label.
BODY_PARTS: tuple[str, ...] = ("torso", "head", "left_arm", "right_arm", "left_leg", "right_leg")
PART_INDEX: dict[str, int] = {name: i for i, name in enumerate(BODY_PARTS)}
#: The arm parts (hands included): penetration and the contact metric's hand/body split read them.
ARM_PARTS: tuple[int, ...] = (PART_INDEX["left_arm"], PART_INDEX["right_arm"])
#: The bones whose sensors observe contacts (the Contact Error's hand sensors), by name.
HAND_BONES: tuple[str, ...] = ("LeftHand", "RightHand")

#: Body part of every canonical joint (a vertex dominated by the joint gets this label).
JOINT_PART: tuple[str, ...] = (
    "torso", "torso", "torso", "torso", "head", "head",
    "left_leg", "left_leg", "left_leg", "left_leg",
    "right_leg", "right_leg", "right_leg", "right_leg",
    "torso", "left_arm", "left_arm", "left_arm",
    "torso", "right_arm", "right_arm", "right_arm",
)


def children_of(parents) -> list[list[int]]:
    """Children lists of a parent array: ``children[i]`` are the joints whose parent is ``i``."""
    kids: list[list[int]] = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            kids[p].append(j)
    return kids


@dataclass
class Skeleton:
    """A joint hierarchy with its rest pose.

    Attributes:
        names: joint names, ``N`` of them.
        parents: parent index of every joint, ``-1`` for the root; parents come before children.
        offsets: (N, 3) float32 rest offsets of each joint from its parent in centimetres, in the
            world-aligned rest frame (all rest rotations are identity). ``offsets[0]`` is the rest
            position of the root.
    """

    names: list[str]
    parents: list[int]
    offsets: torch.Tensor
    _rest_positions: torch.Tensor | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.names = list(self.names)
        self.parents = [int(p) for p in self.parents]
        self.offsets = torch.as_tensor(self.offsets, dtype=torch.float32).reshape(-1, 3)
        if not (len(self.names) == len(self.parents) == self.offsets.shape[0]):
            raise ValueError(
                f"Skeleton: {len(self.names)} names, {len(self.parents)} parents and "
                f"{self.offsets.shape[0]} offsets; all three must agree"
            )
        for j, p in enumerate(self.parents):
            if p >= j:
                raise ValueError(f"Skeleton: joint {self.names[j]!r} has parent {p}; parents must come first")

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def rest_positions(self) -> torch.Tensor:
        """(N, 3) rest joint positions in centimetres (sum of offsets along each chain)."""
        if self._rest_positions is None:
            pos = torch.zeros_like(self.offsets)
            for j, p in enumerate(self.parents):
                pos[j] = self.offsets[j] if p < 0 else pos[p] + self.offsets[j]
            self._rest_positions = pos
        return self._rest_positions

    @classmethod
    def from_rest_positions(cls, names, parents, positions) -> "Skeleton":
        """Build a skeleton from (N, 3) rest joint positions."""
        positions = torch.as_tensor(positions, dtype=torch.float32)
        offsets = positions.clone()
        for j, p in enumerate(parents):
            if p >= 0:
                offsets[j] = positions[j] - positions[p]
        return cls(list(names), list(parents), offsets)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"joint {name!r} is not in this skeleton; joints are {self.names}") from None

    def to_dict(self) -> dict:
        return {"names": list(self.names), "parents": list(self.parents), "offsets": self.offsets.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Skeleton":
        return cls(d["names"], d["parents"], torch.tensor(d["offsets"], dtype=torch.float32))


def canonical_skeleton(offsets) -> Skeleton:
    """The canonical 22-joint skeleton with the given (22, 3) rest offsets in centimetres."""
    return Skeleton(list(CANONICAL_JOINTS), list(CANONICAL_PARENTS), offsets)
