"""BVH (Biovision Hierarchy) reader and writer.

The parser is hand written (a line-aware tokenizer for the ``HIERARCHY`` section and a vectorised
numeric read of the ``MOTION`` section): no well-kept BVH package on PyPI handles every variant this
project meets (any channel order, 3 or 6 channels per joint, 6 channels on every joint as the Bandai
Namco files have, several roots, ``End Site`` blocks kept for writing) *and* reports malformed files
by line, so we keep our own.

Conventions (the ones Blender, MotionBuilder and the CMU/Mixamo/Bandai exports use):

* the local transform of a joint is ``T · R``; ``T`` is the joint's position channels when it has
  any (absolute local position, each missing axis taken from ``OFFSET``), otherwise its ``OFFSET``;
* ``R`` is the product of the rotation channels *in the order written*, intrinsic: for
  ``Zrotation Xrotation Yrotation`` it is ``Rz · Rx · Ry``; angles are in degrees;
* the rest pose of the file is every angle zero, joints at the cumulative ``OFFSET`` s.

Public functions: :func:`parse_bvh`, :func:`bvh_local_transforms`, :func:`read_bvh`,
:func:`read_bvh_motion`, :func:`write_bvh`, :func:`write_bvh_motion`.
"""

from __future__ import annotations

import io
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..atomic import atomic_write_text
from ..errors import FileFormatError, InvalidValueError
from ..joint_map import JointMap, map_joints
from ..motion import Motion
from .rig import (
    SourceRig, canonical_pose_from_globals, canonical_skeleton_from_rig, rig_fk, rig_locals_from_canonical,
)

#: Channel names, canonical spelling (the parser accepts any letter case).
CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CHANNEL_LOOKUP = {c.lower(): c for c in CHANNEL_NAMES}

#: Channels the writer gives joints of rigs that did not come from a BVH file.
DEFAULT_ROOT_CHANNELS = ["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"]
DEFAULT_JOINT_CHANNELS = ["Zrotation", "Yrotation", "Xrotation"]

#: A local translation that differs from the OFFSET by more than this (cm) needs position channels.
_TRANSLATION_TOL = 1e-4

_TOKEN = re.compile(r"[{}]|[^\s{}]+")


@dataclass
class BvhData:
    """The contents of a BVH file, as written.

    Attributes:
        names: joint names (J), in file order (parents first).
        parents: parent index per joint, -1 for roots.
        offsets: (J, 3) float64 ``OFFSET`` of every joint.
        channels: per joint, its channel names in file order (canonical spelling, e.g. ``Zrotation``).
        end_sites: joint index -> (3,) ``OFFSET`` of its ``End Site``.
        frames: (T, C) float64 channel values, C = total channel count.
        frame_time: seconds per frame.
        path: the file the data came from (for messages), ``""`` when unknown.
    """

    names: list[str]
    parents: list[int]
    offsets: np.ndarray
    channels: list[list[str]]
    end_sites: dict[int, np.ndarray]
    frames: np.ndarray
    frame_time: float
    path: str = ""
    _starts: list[int] | None = field(default=None, repr=False, compare=False)

    @property
    def num_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def num_channels(self) -> int:
        return sum(len(c) for c in self.channels)

    @property
    def channel_starts(self) -> list[int]:
        """Column of each joint's first channel in :attr:`frames`."""
        if self._starts is None:
            starts, k = [], 0
            for ch in self.channels:
                starts.append(k)
                k += len(ch)
            self._starts = starts
        return self._starts

    @property
    def fps(self) -> float:
        return fps_from_frame_time(self.frame_time)


def fps_from_frame_time(frame_time: float) -> float:
    """``1 / frame_time``, snapped to the whole number a rounded frame time stands for.

    ``Frame Time: 0.016667`` is 60 fps written with 6 decimals; the raw inverse (59.9988) would make
    every resampling slightly off. The snap happens only when the integer rate reproduces the frame
    time to within the precision it was written with (5e-6 s).
    """
    fps = 1.0 / frame_time
    r = round(fps)
    if r > 0 and abs(1.0 / r - frame_time) < 5e-6:
        return float(r)
    return fps


# ----------------------------------------------------------------------------------------- parsing


class _Tokens:
    """Tokens of the hierarchy section with their 1-based line numbers."""

    def __init__(self, lines: list[str], path):
        self.items: list[tuple[str, int]] = []
        for i, line in enumerate(lines):
            for m in _TOKEN.finditer(line):
                self.items.append((m.group(0), i + 1))
        self.pos = 0
        self.path = path
        self.last_line = len(lines)

    def peek(self):
        return self.items[self.pos] if self.pos < len(self.items) else (None, self.last_line)

    def next(self, expected: str):
        if self.pos >= len(self.items):
            raise FileFormatError(self.path, f"line {self.last_line}: the hierarchy ends early; expected {expected}")
        tok = self.items[self.pos]
        self.pos += 1
        return tok

    def expect(self, word: str, context: str):
        tok, line = self.next(f"{word!r} {context}")
        if tok.lower() != word.lower():
            raise FileFormatError(self.path, f"line {line}: expected {word!r} {context}, found {tok!r}")
        return line

    def numbers(self, n: int, what: str) -> np.ndarray:
        out = np.empty(n)
        for k in range(n):
            tok, line = self.next(f"{n} numbers for {what}")
            try:
                out[k] = float(tok)
            except ValueError:
                raise FileFormatError(self.path, f"line {line}: expected {n} numbers for {what}, "
                                                 f"found {tok!r}") from None
            if not np.isfinite(out[k]):
                raise FileFormatError(self.path, f"line {line}: {what} holds {tok!r}; it must be finite")
        return out

    def rest_of_line(self, line: int) -> list[str]:
        """Consume the tokens still on ``line`` (other than braces)."""
        out = []
        while self.pos < len(self.items) and self.items[self.pos][1] == line and self.items[self.pos][0] not in "{}":
            out.append(self.items[self.pos][0])
            self.pos += 1
        return out


def _chain(parents, j):
    """``j`` and its ancestors, innermost first."""
    out = []
    while j >= 0:
        out.append(j)
        j = parents[j]
    return out


def _parse_hierarchy(tok: _Tokens):
    names: list[str] = []
    parents: list[int] = []
    offsets: list[np.ndarray] = []
    channels: list[list[str]] = []
    end_sites: dict[int, np.ndarray] = {}
    path = tok.path

    first, line = tok.next("'HIERARCHY'")
    if first.upper() != "HIERARCHY":
        raise FileFormatError(path, f"line {line}: expected 'HIERARCHY' at the start of a BVH file, found {first!r}")

    def joint(parent: int, kw_line: int, kind: str):
        name_parts = tok.rest_of_line(kw_line)
        if not name_parts:
            raise FileFormatError(path, f"line {kw_line}: {kind} without a joint name")
        name = " ".join(name_parts)
        j = len(names)
        names.append(name)
        parents.append(parent)
        offsets.append(np.zeros(3))
        channels.append([])
        tok.expect("{", f"to open joint {name!r} (line {kw_line})")
        have_offset = False
        while True:
            if tok.peek()[0] is None:
                open_joints = [names[k] for k in _chain(parents, j)]
                raise FileFormatError(path, f"line {tok.last_line}: the hierarchy ends while joint(s) "
                                            f"{', '.join(map(repr, open_joints))} are still open (joint {name!r} "
                                            f"opened line {kw_line}); the braces are unbalanced")
            word, wline = tok.next(f"'}}' to close joint {name!r} (opened line {kw_line})")
            w = word.upper()
            if w == "OFFSET":
                offsets[j] = tok.numbers(3, f"the OFFSET of {name!r}")
                have_offset = True
            elif w == "CHANNELS":
                cnt_tok, cline = tok.next(f"the channel count of {name!r}")
                try:
                    count = int(cnt_tok)
                except ValueError:
                    raise FileFormatError(path, f"line {cline}: expected the channel count of {name!r}, "
                                                f"found {cnt_tok!r}") from None
                if not 0 <= count <= 6:
                    raise FileFormatError(path, f"line {cline}: joint {name!r} declares {count} channels; "
                                                f"a joint has 0 to 6")
                chans = []
                for _ in range(count):
                    c, cl = tok.next(f"{count} channel names for {name!r}")
                    canon = _CHANNEL_LOOKUP.get(c.lower())
                    if canon is None:
                        raise FileFormatError(path, f"line {cl}: unknown channel {c!r} of joint {name!r} "
                                                    f"(CHANNELS {count} expects {count} names from "
                                                    f"{', '.join(CHANNEL_NAMES)})")
                    if canon in chans:
                        raise FileFormatError(path, f"line {cl}: channel {canon} appears twice on joint {name!r}")
                    chans.append(canon)
                channels[j] = chans
            elif w == "JOINT":
                if not have_offset:
                    raise FileFormatError(path, f"line {wline}: joint {name!r} has no OFFSET before its children")
                joint(j, wline, "JOINT")
            elif w == "END":
                tok.expect("Site", "after 'End'")
                tok.expect("{", f"to open the End Site of {name!r}")
                end_sites[j] = None
                tok.expect("OFFSET", f"in the End Site of {name!r}")
                end_sites[j] = tok.numbers(3, f"the End Site OFFSET of {name!r}")
                tok.expect("}", f"to close the End Site of {name!r}")
            elif word == "}":
                if not have_offset:
                    raise FileFormatError(path, f"line {wline}: joint {name!r} has no OFFSET")
                return
            elif w == "MOTION" or w == "ROOT":
                raise FileFormatError(path, f"line {wline}: found {word!r} while joint {name!r} (line {kw_line}) "
                                            f"is still open; the braces are unbalanced")
            else:
                raise FileFormatError(path, f"line {wline}: unexpected {word!r} in joint {name!r}; expected "
                                            f"OFFSET, CHANNELS, JOINT, End Site or '}}'")

    while True:
        word, line = tok.peek()
        if word is None:
            break
        tok.next("ROOT")
        if word.upper() != "ROOT":
            if word == "}":
                raise FileFormatError(path, f"line {line}: unexpected '}}'; the braces are unbalanced")
            raise FileFormatError(path, f"line {line}: expected 'ROOT' or 'MOTION', found {word!r}")
        joint(-1, line, "ROOT")
    if not names:
        raise FileFormatError(path, "the HIERARCHY section declares no ROOT joint")
    return names, parents, np.array(offsets, dtype=np.float64).reshape(-1, 3), channels, end_sites


def _header_value(lines, k, pattern, what, path):
    """Skip blank lines from ``k``; the next must match ``pattern``. Returns (value string, next index)."""
    while k < len(lines) and not lines[k].strip():
        k += 1
    if k >= len(lines):
        raise FileFormatError(path, f"line {len(lines)}: the file ends before the {what!r} line of the MOTION section")
    m = re.match(pattern, lines[k].strip(), flags=re.IGNORECASE)
    if not m:
        raise FileFormatError(path, f"line {k + 1}: expected {what!r}, found {lines[k].strip()[:60]!r}")
    return m.group(1), k + 1


def _read_text(path: Path) -> str:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise FileFormatError(path, f"cannot read the file ({exc.strerror or exc})") from exc
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def parse_bvh(path) -> BvhData:
    """Read a BVH file as written (hierarchy, channel orders, raw frame values).

    Raises:
        FileFormatError: naming the file, the line and what was expected, for a truncated file, unbalanced
            braces, a missing ``MOTION``/``Frames``/``Frame Time``, unknown channel names, a frame whose
            value count differs from the hierarchy's channel count, non-numeric or NaN values.
    """
    path = Path(path)
    lines = _read_text(path).splitlines()
    motion_line = next((i for i, ln in enumerate(lines) if ln.strip().upper() == "MOTION"), None)
    hier_lines = lines if motion_line is None else lines[:motion_line]
    names, parents, offsets, channels, end_sites = _parse_hierarchy(_Tokens(hier_lines, path))
    if motion_line is None:
        raise FileFormatError(path, f"line {len(lines)}: the file ends without a MOTION section "
                                    f"(expected 'MOTION', 'Frames: N', 'Frame Time: t' after the hierarchy)")
    n_str, k = _header_value(lines, motion_line + 1, r"^frames\s*:?\s*(\S+)$", "Frames: N", path)
    try:
        n_frames = int(n_str)
        if n_frames < 0:
            raise ValueError
    except ValueError:
        raise FileFormatError(path, f"line {k}: 'Frames:' must be followed by a frame count, found {n_str!r}") from None
    t_str, k = _header_value(lines, k, r"^frame\s*time\s*:?\s*(\S+)$", "Frame Time: t", path)
    try:
        frame_time = float(t_str)
    except ValueError:
        frame_time = float("nan")
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise FileFormatError(path, f"line {k}: 'Frame Time:' must be a positive number of seconds, found {t_str!r}")

    n_chan = sum(len(c) for c in channels)
    frames = _parse_frames(lines, k, n_frames, n_chan, path)
    data = BvhData(names, parents, offsets, channels, end_sites, frames, frame_time, str(path))
    _check_finite(data, k, path)
    return data


def _parse_frames(lines, first, n_frames, n_chan, path) -> np.ndarray:
    rows = []  # (line number, tokens)
    for i in range(first, len(lines)):
        toks = lines[i].split()
        if toks:
            rows.append((i + 1, toks))
    last_line = rows[-1][0] if rows else len(lines)
    for f, (ln, toks) in enumerate(rows):
        if len(toks) != n_chan:
            if f == len(rows) - 1 and len(toks) < n_chan and f < n_frames:
                raise FileFormatError(path, f"line {ln}: the file is truncated: frame {f} has only {len(toks)} of "
                                            f"{n_chan} values and the file ends there ('Frames: {n_frames}' "
                                            f"declared)")
            raise FileFormatError(path, f"line {ln}: frame {f} has {len(toks)} values, the hierarchy declares "
                                        f"{n_chan} channels")
    if len(rows) < n_frames:
        raise FileFormatError(path, f"line {last_line}: the file is truncated: it ends after {len(rows)} of the "
                                    f"{n_frames} frames that 'Frames: {n_frames}' declares")
    if len(rows) > n_frames:
        raise FileFormatError(path, f"line {rows[n_frames][0]}: 'Frames: {n_frames}' declared but the file holds "
                                    f"{len(rows)} frame lines")
    if n_chan == 0 or n_frames == 0:
        return np.zeros((n_frames, n_chan))
    flat = [t for _, toks in rows for t in toks]
    try:
        values = np.array(flat, dtype=np.float64)
    except ValueError:
        for f, (ln, toks) in enumerate(rows):
            for c, t in enumerate(toks):
                try:
                    float(t)
                except ValueError:
                    raise FileFormatError(path, f"line {ln}: frame {f}, value {c + 1}: {t!r} is not a number") from None
        raise  # pragma: no cover - numpy and float() disagree
    return values.reshape(n_frames, n_chan)


def _check_finite(data: BvhData, first_line: int, path) -> None:
    bad = ~np.isfinite(data.frames)
    if not bad.any():
        return
    f, c = (int(v) for v in np.argwhere(bad)[0])
    starts = data.channel_starts
    j = max(i for i, s in enumerate(starts) if s <= c and len(data.channels[i]) > c - s)
    chan = data.channels[j][c - starts[j]]
    kind = "rotation" if chan.endswith("rotation") else "position"
    val = data.frames[f, c]
    what = "NaN" if np.isnan(val) else "infinite"
    raise FileFormatError(path, f"{what} {kind} in frame {f}, joint {data.names[j]!r} (channel {chan}); "
                                f"every channel value must be finite")


# ----------------------------------------------------------------------------------------- transforms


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
        rot = Rotation.from_euler(axes.upper(), angles.reshape(-1, len(axes)), degrees=True).as_matrix()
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
    rotations, root = canonical_pose_from_globals(global_tf, rig, jmap)
    motion = Motion(root, rotations, fps=fps, name=path.stem, source=str(path))
    motion.skeleton = canonical_skeleton_from_rig(rig, jmap)
    motion.rig = rig
    motion.joint_map = jmap
    return motion


# ----------------------------------------------------------------------------------------- writing


def _euler(rot: np.ndarray, rot_channels: list[str]) -> np.ndarray:
    """(N, 3, 3) -> (N, k) angles (degrees) for the k rotation channels, intrinsic, in channel order."""
    axes = "".join(c[0] for c in rot_channels)
    if not axes:
        return np.zeros((rot.shape[0], 0))
    full = axes + "".join(a for a in "XYZ" if a not in axes)  # complete to 3 axes; the extra angles are ~0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gimbal lock: scipy still returns angles that rebuild the matrix
        ang = Rotation.from_matrix(rot).as_euler(full, degrees=True)
    return ang[:, : len(axes)]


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
        ang = _euler(local[:, j, :3, :3], rot_ch) if T else np.zeros((0, len(rot_ch)))
        missing = [a for a in range(3) if "XYZ"[a] + "position" not in chans]
        if T and missing and np.abs(trans[:, missing] - offsets[j][missing]).max() > _TRANSLATION_TOL:
            frozen.append(names[j])
        if len(rot_ch) < 3 and T:
            from_ch = Rotation.from_euler("".join(c[0] for c in rot_ch).upper() or "X",
                                          ang if rot_ch else np.zeros((T, 1)), degrees=True).as_matrix()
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
