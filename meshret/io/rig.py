"""A rig as a file stores it (:class:`SourceRig`), and its exact conversion to and from the canonical skeleton.

Every reader (BVH, glTF, npz, FBX) produces a :class:`SourceRig` (the file's own joints and their
rest pose) and, for animations, per-frame *global* joint transforms. This module turns those into the
canonical :class:`~meshret.skeleton.Skeleton` and :class:`~meshret.motion.Motion` and back.

The canonical rest frame is *world aligned*: every canonical joint has identity rotation at rest,
and its offset is the world-space difference of rest joint positions. A rig whose rest joints carry
rotations (glTF bind poses) is handled by expressing every pose as the world rotation *relative to
rest*, ``R'_j = R_j(t) · R_j(rest)ᵀ``, which is exactly the rotation of the skinning matrix
``G_j(t) · B_j⁻¹``; skinning is therefore unchanged by the conversion.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from ..joint_map import JointMap, synthesise_rest_positions
from ..rotations import nearest_rotation_np
from ..skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS, NUM_JOINTS, Skeleton


@dataclass
class SourceRig:
    """The joints of a file, before mapping.

    Attributes:
        names: joint names as the file spells them (J).
        parents: parent index per joint, -1 for roots; parents come first.
        rest_global: (J, 4, 4) float64 world transforms of the joints in the rest (bind) pose, cm.
        meta: format specific data a writer needs (BVH channel orders, glTF node indices, ...).
    """

    names: list[str]
    parents: list[int]
    rest_global: np.ndarray
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.names = list(self.names)
        self.parents = [int(p) for p in self.parents]
        self.rest_global = np.asarray(self.rest_global, dtype=np.float64).reshape(-1, 4, 4)

    @property
    def rest_local(self) -> np.ndarray:
        """(J, 4, 4) rest transforms of each joint relative to its parent."""
        out = self.rest_global.copy()
        for j, p in enumerate(self.parents):
            if p >= 0:
                out[j] = np.linalg.inv(self.rest_global[p]) @ self.rest_global[j]
        return out

    def to_dict(self) -> dict:
        return {
            "names": self.names, "parents": self.parents,
            "rest_global": self.rest_global.tolist(), "meta": _plain(self.meta),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "SourceRig":
        return cls(d["names"], d["parents"], np.asarray(d["rest_global"]), dict(d.get("meta", {})))


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


def canonical_rest_positions(rig: SourceRig, jmap: JointMap) -> np.ndarray:
    """(22, 3) float64 rest positions of the canonical joints (synthesised ones by :mod:`meshret.joint_map`'s rules)."""
    pos = np.zeros((NUM_JOINTS, 3))
    for c, s in enumerate(jmap.source):
        if s is not None:
            pos[c] = rig.rest_global[s, :3, 3]
    return synthesise_rest_positions(pos, jmap.source)


def canonical_skeleton_from_rig(rig: SourceRig, jmap: JointMap) -> Skeleton:
    """The canonical skeleton of a rig, world aligned, offsets in cm."""
    pos = canonical_rest_positions(rig, jmap)
    return Skeleton.from_rest_positions(CANONICAL_JOINTS, CANONICAL_PARENTS, torch.tensor(pos, dtype=torch.float32))


def rig_fk(rig: SourceRig, local: np.ndarray) -> np.ndarray:
    """Global transforms (T, J, 4, 4) from local transforms (T, J, 4, 4) of the rig."""
    glob = np.empty_like(local)
    for j, p in enumerate(rig.parents):
        glob[:, j] = local[:, j] if p < 0 else glob[:, p] @ local[:, j]
    return glob


def canonical_pose_from_globals(global_tf: np.ndarray, rig: SourceRig, jmap: JointMap):
    """Canonical local rotations and root translation from rig global transforms.

    Args:
        global_tf: (T, J, 4, 4) world transforms of the rig's joints, cm.

    Returns:
        rotations: (T, 22, 3, 3) float64 canonical local rotation matrices.
        root: (T, 3) float64 world position of the canonical hips.
    """
    global_tf = np.asarray(global_tf, dtype=np.float64)
    T = global_tf.shape[0]
    world = np.empty((T, NUM_JOINTS, 3, 3))
    for c, s in enumerate(jmap.source):
        if s is None:
            world[:, c] = world[:, CANONICAL_PARENTS[c]]
        else:
            world[:, c] = global_tf[:, s, :3, :3] @ rig.rest_global[s, :3, :3].T
    local = world.copy()
    for c, p in enumerate(CANONICAL_PARENTS):
        if p >= 0:
            local[:, c] = np.swapaxes(world[:, p], -1, -2) @ world[:, c]
    local = nearest_rotation_np(local)
    root = global_tf[:, jmap.source[0], :3, 3].copy()
    return local, root


def rig_locals_from_canonical(rotations: np.ndarray, root: np.ndarray, offsets: np.ndarray, rig: SourceRig,
                              jmap: JointMap) -> np.ndarray:
    """Rig local transforms (T, J, 4, 4) that pose the rig as the canonical motion does.

    Canonical joints are driven; every other joint keeps its rest local transform.

    Args:
        rotations: (T, 22, 3, 3) canonical local rotations.
        root: (T, 3) canonical root positions, cm.
        offsets: (22, 3) canonical rest offsets, cm.
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    T = rotations.shape[0]
    world = np.empty_like(rotations)
    pos = np.empty((T, NUM_JOINTS, 3))
    for c, p in enumerate(CANONICAL_PARENTS):
        if p < 0:
            world[:, c] = rotations[:, c]
            pos[:, c] = root
        else:
            world[:, c] = world[:, p] @ rotations[:, c]
            pos[:, c] = pos[:, p] + world[:, p] @ offsets[c]
    canon_of = {s: c for c, s in enumerate(jmap.source) if s is not None}
    rest_local = rig.rest_local
    J = len(rig.names)
    local = np.broadcast_to(rest_local, (T, J, 4, 4)).copy()
    glob = np.empty((T, J, 4, 4))
    for j, p in enumerate(rig.parents):
        if j in canon_of:
            c = canon_of[j]
            g = np.zeros((T, 4, 4))
            g[:, :3, :3] = world[:, c] @ rig.rest_global[j, :3, :3]
            g[:, :3, 3] = pos[:, c]
            g[:, 3, 3] = 1.0
            glob[:, j] = g
            local[:, j] = g if p < 0 else np.linalg.inv(glob[:, p]) @ g
        else:
            glob[:, j] = local[:, j] if p < 0 else glob[:, p] @ local[:, j]
    return local


def fold_weights(weights: np.ndarray, jmap: JointMap) -> np.ndarray:
    """Fold (V, J) rig skin weights onto the canonical joints: (V, 22), rows still summing as before."""
    weights = np.asarray(weights, dtype=np.float64)
    out = np.zeros((weights.shape[0], NUM_JOINTS))
    np.add.at(out.T, np.asarray(jmap.fold), weights.T)
    return out
