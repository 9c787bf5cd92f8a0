"""BVH to rig and motion: local transforms from the channels, world transforms, the canonical motion."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...errors import FileFormatError
from ...joint_map import map_joints
from ...motion import Motion
from ...rotations import euler_to_matrix_np
from ..arm_rest import arm_rest_turns, straighten_rig
from ..rig import SourceRig, canonical_pose_from_globals, canonical_skeleton_from_rig, rig_fk
from .data import BvhData
from .parser import parse_bvh


def _rotation_axes(channels: list[str]) -> str:
    return "".join(c[0] for c in channels if c.endswith("rotation"))


def bvh_local_transforms(data: BvhData) -> np.ndarray:
    """(T, J, 4, 4) float64 local joint transforms of every frame.

    Translation: the joint's position channels (missing axes from ``OFFSET``), else its ``OFFSET``.
    Rotation: the rotation channels composed intrinsically in the written order, degrees.
    """
    T, J = data.num_frames, len(data.names)
    out = np.zeros((T, J, 4, 4))
    out[:, :, 3, 3] = 1.0
    out[:, :, :3, 3] = data.offsets[None]
    groups: dict[str, list[tuple[int, list[int]]]] = {}
    for j, (chans, s) in enumerate(zip(data.channels, data.channel_starts)):
        for k, c in enumerate(chans):
            if c.endswith("position"):
                out[:, j, "XYZ".index(c[0]), 3] = data.frames[:, s + k]
        axes = _rotation_axes(chans)
        if axes:
            cols = [s + k for k, c in enumerate(chans) if c.endswith("rotation")]
            groups.setdefault(axes, []).append((j, cols))
    for j in range(J):
        if not _rotation_axes(data.channels[j]):
            out[:, j, :3, :3] = np.eye(3)
    for axes, members in groups.items():
        joints = [j for j, _ in members]
        cols = np.array([c for _, c in members])  # (n, k)
        angles = data.frames[:, cols]  # (T, n, k)
        if T == 0:
            continue
        rot = euler_to_matrix_np(axes, angles.reshape(-1, len(axes)))
        out[:, joints, :3, :3] = rot.reshape(T, len(joints), 3, 3)
    return out


def _rest_global(data: BvhData) -> np.ndarray:
    J = len(data.names)
    rest = np.tile(np.eye(4), (J, 1, 1))
    for j, p in enumerate(data.parents):
        rest[j, :3, 3] = data.offsets[j] if p < 0 else rest[p, :3, 3] + data.offsets[j]
    return rest


def read_bvh(path):
    """Read a BVH file as a rig and its animation.

    Returns:
        rig: :class:`SourceRig` whose rest pose is the BVH rest pose (all angles zero, identity rotations at
            the cumulative OFFSETs); ``rig.meta`` holds ``format``, ``channels``, ``offsets``, ``end_sites``
            (JSON-safe lists) for :func:`write_bvh`.
        global_tf: (T, J, 4, 4) float64 world transforms per frame, file units (cm for Mixamo).
        fps: frames per second (see :func:`fps_from_frame_time`).
        data: the :class:`BvhData` as parsed.
    """
    data = parse_bvh(path)
    meta = {
        "format": "bvh",
        "channels": [list(c) for c in data.channels],
        "offsets": data.offsets.tolist(),
        "end_sites": {str(j): [float(v) for v in o] for j, o in data.end_sites.items()},
        "frame_time": float(data.frame_time),
    }
    rig = SourceRig(data.names, data.parents, _rest_global(data), meta)
    global_tf = rig_fk(rig, bvh_local_transforms(data))
    return rig, global_tf, data.fps, data


def read_bvh_motion(path, mapping=None) -> Motion:
    """Read a BVH clip onto the canonical 22-joint skeleton.

    The returned :class:`Motion` also carries ``skeleton`` (the canonical skeleton of the file's rest pose),
    ``rig`` (the :class:`SourceRig`) and ``joint_map`` (the :class:`JointMap`) as attributes.

    Args:
        mapping: optional ``{canonical: rig_name}`` dict or mapping file, see :func:`meshret.joint_map.map_joints`.
    """
    path = Path(path)
    rig, global_tf, fps, data = read_bvh(path)
    if data.num_frames == 0:
        raise FileFormatError(path, "'Frames: 0': the file holds no frames; a motion needs at least one")
    jmap = map_joints(rig.names, rig.parents, mapping, where=str(path))
    rig = straighten_rig(rig, arm_rest_turns(rig, jmap))  # poses read against a T-posed rest (io.arm_rest)
    rotations, root = canonical_pose_from_globals(global_tf, rig, jmap)
    motion = Motion(root, rotations, fps=fps, name=path.stem, source=str(path))
    motion.skeleton = canonical_skeleton_from_rig(rig, jmap)
    motion.rig = rig
    motion.joint_map = jmap
    return motion
