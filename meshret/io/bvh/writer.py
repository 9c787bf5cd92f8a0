"""The BVH writer: a rig's hierarchy, OFFSETs and channel orders, frames from local transforms."""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np

from ...atomic import atomic_write_text
from ...errors import FileFormatError, InvalidValueError
from ...joint_map import JointMap
from ...motion import Motion
from ...rotations import euler_to_matrix_np, matrix_to_euler_np
from ..rig import SourceRig, rig_locals_from_canonical

#: Channels the writer gives joints of rigs that did not come from a BVH file.
DEFAULT_ROOT_CHANNELS = ["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"]
DEFAULT_JOINT_CHANNELS = ["Zrotation", "Yrotation", "Xrotation"]

#: A local translation that differs from the OFFSET by more than this (cm) needs position channels.
_TRANSLATION_TOL = 1e-4


def _writer_layout(rig: SourceRig, local: np.ndarray):
    """Channels, OFFSETs and End Sites the written file uses, and the BVH-frame local transforms."""
    J = len(rig.names)
    # BVH has no rest rotations: express every joint relative to its rest orientation (world aligned), the
    # exact change of frame L'_j = A_p · L_j · A_jᵀ with A the rest rotation. For rigs with identity rest
    # rotations (BVH, npz) this is L_j itself.
    A = np.tile(np.eye(4), (J, 1, 1))
    A[:, :3, :3] = rig.rest_global[:, :3, :3]
    At = np.swapaxes(A, -1, -2)
    rest_rot_identity = np.allclose(A, np.eye(4), atol=1e-12)
    if not rest_rot_identity:
        local = local.copy()
        for j, p in enumerate(rig.parents):
            left = A[p] if p >= 0 else np.eye(4)
            local[:, j] = left @ local[:, j] @ At[j]
    meta = rig.meta or {}
    from_bvh = meta.get("format") == "bvh" and len(meta.get("channels", [])) == J
    if from_bvh:
        channels = [list(c) for c in meta["channels"]]
        offsets = np.asarray(meta.get("offsets", rig.rest_local[:, :3, 3]), dtype=np.float64).reshape(J, 3)
        end_sites = {int(k): np.asarray(v, dtype=np.float64) for k, v in meta.get("end_sites", {}).items()}
    else:
        rest_pos = rig.rest_global[:, :3, 3]
        offsets = np.array([rest_pos[j] - (rest_pos[p] if p >= 0 else 0) for j, p in enumerate(rig.parents)])
        channels = []
        for j, p in enumerate(rig.parents):
            moves = local.shape[0] and np.abs(local[:, j, :3, 3] - offsets[j]).max() > _TRANSLATION_TOL
            channels.append(list(DEFAULT_ROOT_CHANNELS if p < 0 or moves else DEFAULT_JOINT_CHANNELS))
        has_child = {p for p in rig.parents if p >= 0}
        end_sites = {}
        for j in range(J):
            if j not in has_child:
                d = offsets[j]
                n = np.linalg.norm(d)
                end_sites[j] = d / n * min(max(0.25 * n, 1.0), 10.0) if n > 1e-9 else np.array([0.0, 1.0, 0.0])
    return channels, offsets, end_sites, local


def _dfs_order(parents) -> list[int]:
    """Joints in the depth-first order the HIERARCHY section lists them (and the frame columns follow)."""
    children: list[list[int]] = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    order: list[int] = []

    def visit(j):
        order.append(j)
        for c in children[j]:
            visit(c)

    for j, p in enumerate(parents):
        if p < 0:
            visit(j)
    return order


def _frames_from_locals(local: np.ndarray, channels, offsets, names, order=None) -> np.ndarray:
    """Frame columns in hierarchy (depth-first) order: a rig stored in another order is written correctly."""
    T, J = local.shape[:2]
    cols = []
    frozen = []
    for j in (order if order is not None else range(J)):
        chans = channels[j]
        trans = local[:, j, :3, 3]
        rot_ch = [c for c in chans if c.endswith("rotation")]
        axes = "".join(c[0] for c in rot_ch)
        ang = matrix_to_euler_np(local[:, j, :3, :3], axes) if T else np.zeros((0, len(rot_ch)))
        missing = [a for a in range(3) if "XYZ"[a] + "position" not in chans]
        if T and missing and np.abs(trans[:, missing] - offsets[j][missing]).max() > _TRANSLATION_TOL:
            frozen.append(names[j])
        if len(rot_ch) < 3 and T:
            from_ch = euler_to_matrix_np(axes or "X", ang if rot_ch else np.zeros((T, 1)))
            if np.abs(from_ch - local[:, j, :3, :3]).max() > 1e-6:
                frozen.append(names[j])
        ri = 0
        for c in chans:
            if c.endswith("position"):
                cols.append(trans[:, "XYZ".index(c[0])])
            else:
                cols.append(ang[:, ri])
                ri += 1
    if frozen:
        warnings.warn(f"write_bvh: the channels of joints {sorted(set(frozen))} cannot hold their whole motion "
                      f"(translation away from OFFSET without position channels, or rotation about a missing axis); "
                      f"the file keeps what the channels can express", stacklevel=3)
    return np.stack(cols, axis=1) if cols else np.zeros((T, 0))


def _fmt(v) -> str:
    s = f"{float(v):.6f}"
    return "0.000000" if s == "-0.000000" else s


def write_bvh(path, rig: SourceRig, local_tf, fps: float) -> None:
    """Write a BVH of the rig's own hierarchy, names and (for rigs read from BVH) channel orders.

    Rigs from other formats get ``Xposition Yposition Zposition Zrotation Yrotation Xrotation`` on roots and
    ``Zrotation Yrotation Xrotation`` elsewhere (plus position channels on any joint whose translation moves
    off its rest offset), ``OFFSET`` = the world-aligned rest offset, and an ``End Site`` on leaves. Values
    have 6 decimals. The file is written to a temporary file beside it and moved into place, so a failure
    never leaves a partial file.

    Args:
        local_tf: (T, J, 4, 4) local transforms of the rig's joints (the convention of :func:`rig_fk`).
        fps: frames per second.

    Raises:
        FileFormatError: when the output folder does not exist.
        InvalidValueError: for a wrong shape, non-finite transforms or a non-positive fps.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise FileFormatError(path, f"the output folder {str(folder)!r} does not exist; create it first")
    local_tf = np.asarray(local_tf, dtype=np.float64)
    J = len(rig.names)
    if local_tf.ndim != 4 or local_tf.shape[1:] != (J, 4, 4):
        raise InvalidValueError(f"{path}: local transforms must be (T, {J}, 4, 4) for this rig, "
                                f"got {tuple(local_tf.shape)}")
    if not np.isfinite(local_tf).all():
        f = int(np.argwhere(~np.isfinite(local_tf))[0][0])
        raise InvalidValueError(f"{path}: local transforms hold NaN or infinite values (first at frame {f})")
    if not (fps and np.isfinite(fps) and fps > 0):
        raise InvalidValueError(f"{path}: fps must be positive, got {fps}")

    channels, offsets, end_sites, local = _writer_layout(rig, local_tf)
    frames = _frames_from_locals(local, channels, offsets, rig.names, _dfs_order(rig.parents))

    out = io.StringIO()
    out.write("HIERARCHY\n")
    children: list[list[int]] = [[] for _ in range(J)]
    for j, p in enumerate(rig.parents):
        if p >= 0:
            children[p].append(j)

    def emit(j: int, depth: int) -> None:
        ind = "\t" * depth
        kw = "ROOT" if rig.parents[j] < 0 else "JOINT"
        out.write(f"{ind}{kw} {rig.names[j]}\n{ind}{{\n")
        out.write(f"{ind}\tOFFSET {' '.join(_fmt(v) for v in offsets[j])}\n")
        out.write(f"{ind}\tCHANNELS {len(channels[j])}{''.join(' ' + c for c in channels[j])}\n")
        for c in children[j]:
            emit(c, depth + 1)
        if j in end_sites:
            out.write(f"{ind}\tEnd Site\n{ind}\t{{\n{ind}\t\tOFFSET {' '.join(_fmt(v) for v in end_sites[j])}\n"
                      f"{ind}\t}}\n")
        out.write(f"{ind}}}\n")

    for j, p in enumerate(rig.parents):
        if p < 0:
            emit(j, 0)
    out.write(f"MOTION\nFrames: {frames.shape[0]}\nFrame Time: {1.0 / fps:.7f}\n")
    if frames.size:
        np.savetxt(out, frames, fmt="%.6f", delimiter=" ")
    else:
        out.write("\n" * frames.shape[0])
    text = out.getvalue()

    atomic_write_text(path, text)


def write_bvh_motion(path, motion: Motion, skeleton_offsets, rig: SourceRig, jmap: JointMap) -> None:
    """Write a canonical :class:`Motion` onto ``rig`` as a BVH (non-canonical joints stay at rest).

    Args:
        skeleton_offsets: (22, 3) canonical rest offsets (numpy or torch), cm — for a motion read with
            :func:`read_bvh_motion`, ``motion.skeleton.offsets``.
        rig, jmap: the rig to write and how the canonical joints map onto it.
    """
    if hasattr(skeleton_offsets, "detach"):
        skeleton_offsets = skeleton_offsets.detach().cpu().double().numpy()
    offsets = np.asarray(skeleton_offsets, dtype=np.float64).reshape(-1, 3)
    local = rig_locals_from_canonical(motion.matrices().double().numpy(), motion.root.double().numpy(), offsets,
                                      rig, jmap)
    write_bvh(path, rig, local, motion.fps)
