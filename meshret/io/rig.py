"""A rig as a file stores it (:class:`SourceRig`), and its exact conversion to and from the canonical skeleton.

Every reader (BVH, glTF, npz, FBX) produces a :class:`SourceRig` (the file's own joints and their
rest pose) and, for animations, per-frame *global* joint transforms. This module turns those into the
canonical :class:`~meshret.skeleton.Skeleton` and :class:`~meshret.motion.Motion` and back.

The canonical rest frame is *world aligned*: every canonical joint has identity rotation at rest,
and its offset is the world-space difference of rest joint positions. A rig whose rest joints carry
rotations (glTF bind poses) is handled by expressing every pose as the world rotation *relative to
rest*, ``R'_j = R_j(t) · R_j(rest)ᵀ``, which is exactly the rotation of the skinning matrix
``G_j(t) · B_j⁻¹``; skinning is therefore unchanged by the conversion.

The canonical frame also *faces +Z* (Mixamo's convention, which Copy and every clip assume: a clip's
"left arm down" is a turn about Z that sends +X to -Y). A rig whose rest pose faces another horizontal
axis (three.js' ``Soldier.glb`` faces -Z) is turned about Y by the quarter turn :func:`rig_facing`
finds, on the way in (rest positions, poses, the mesh: :func:`face_forward`) and back on the way out
(:func:`rig_locals_from_canonical`), so a written file overlays the file it came from. Only whole
quarter turns: a rig a few degrees off +Z (the shared Mixamo characters) is left exactly as it is.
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


def facing_direction(rest_positions: np.ndarray) -> np.ndarray:
    """Horizontal facing direction (3,) of a canonical rest pose: ``left × up`` (+Z for Mixamo, -Z for Soldier.glb).

    ``left`` is the mean of LeftUpLeg/LeftArm minus RightUpLeg/RightArm (Y up, right handed); falls back
    to +Z when it is vertical or zero.
    """
    from ..skeleton import JOINT_INDEX

    p = np.asarray(rest_positions, dtype=np.float64)
    left = (p[JOINT_INDEX["LeftUpLeg"]] + p[JOINT_INDEX["LeftArm"]] - p[JOINT_INDEX["RightUpLeg"]]
            - p[JOINT_INDEX["RightArm"]])
    f = np.cross(left, [0.0, 1.0, 0.0])
    f[1] = 0.0
    n = np.linalg.norm(f)
    return f / n if n > 1e-6 else np.array([0.0, 0.0, 1.0])


def _file_rest_positions(rig: SourceRig, jmap: JointMap) -> np.ndarray:
    """(22, 3) canonical joints' rest positions in the file's own frame (synthesised ones as joint_map rules)."""
    pos = np.zeros((NUM_JOINTS, 3))
    for c, s in enumerate(jmap.source):
        if s is not None:
            pos[c] = rig.rest_global[s, :3, 3]
    return synthesise_rest_positions(pos, jmap.source)


def rig_facing(rig: SourceRig, jmap: JointMap) -> np.ndarray:
    """(3, 3) float64 turn about Y by a whole number of quarter turns taking +Z to the rig's rest facing.

    The identity for a rig that faces +Z within 45°; ``diag(-1, 1, -1)`` for one that faces -Z. The
    canonical frame is the file's frame turned by its transpose (``p_canonical = Fᵀ p_file``).
    """
    f = facing_direction(_file_rest_positions(rig, jmap))
    quarter = int(np.round(np.arctan2(f[0], f[2]) / (np.pi / 2))) % 4
    c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][quarter]
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=np.float64)


def facing_line(rig: SourceRig, jmap: JointMap) -> str:
    """``facing: +Z`` or, for a turned rig, e.g. ``facing: -Z in the file (read turned 180° about Y to face +Z)``."""
    F = rig_facing(rig, jmap)
    if np.array_equal(F, np.eye(3)):
        return "facing: +Z"
    axis = {(0, 1): "+X", (-1, 0): "-Z", (0, -1): "-X"}[(int(F[0, 0]), int(F[0, 2]))]
    degrees = {"+X": 90, "-Z": 180, "-X": 270}[axis]
    return f"facing: {axis} in the file (read turned {degrees}° about Y to face +Z)"


def face_forward(points: np.ndarray, rig: SourceRig, jmap: JointMap) -> np.ndarray:
    """(..., 3) points of the file's frame (a mesh's rest vertices, cm) in the canonical, +Z facing frame."""
    return np.asarray(points, dtype=np.float64) @ rig_facing(rig, jmap)


def canonical_rest_positions(rig: SourceRig, jmap: JointMap) -> np.ndarray:
    """(22, 3) float64 rest positions of the canonical joints, facing +Z (synthesised ones by
    :mod:`meshret.joint_map`'s rules)."""
    return face_forward(_file_rest_positions(rig, jmap), rig, jmap)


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
    F = rig_facing(rig, jmap)
    if not np.array_equal(F, np.eye(3)):  # the same motion seen in the +Z facing frame: Fᵀ · R · F, Fᵀ · p
        local = F.T @ local @ F
        root = root @ F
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
    F = rig_facing(rig, jmap)
    if not np.array_equal(F, np.eye(3)):  # back to the file's own facing: F · R · Fᵀ, F · p
        world = F @ world @ F.T
        pos = pos @ F.T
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
