"""glTF animations: node TRS channels (LINEAR with slerp, STEP, CUBICSPLINE) sampled at a fixed rate."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...errors import FileFormatError
from ...joint_map import map_joints
from ...motion import Motion
from ...rotations import slerp_quaternions_np
from ..arm_rest import arm_rest_turns, straighten_rig
from ..rig import canonical_pose_from_globals, canonical_skeleton_from_rig
from .document import _Doc, _load
from .rig import _rig_data
from .transforms import rigid_cm, trs_matrix


def _anim_name(anim, i: int) -> str:
    return anim.name if anim.name else f"animation_{i}"


def _anim_range(doc: _Doc, anim) -> tuple[float, float, int]:
    t0, t1, keys = np.inf, -np.inf, 0
    for ch in anim.channels:
        smp = anim.samplers[ch.sampler]
        t = doc.accessor(smp.input)[:, 0]
        if t.size:
            t0, t1, keys = min(t0, float(t.min())), max(t1, float(t.max())), max(keys, int(t.size))
    if not np.isfinite(t0):
        t0 = t1 = 0.0
    return t0, t1, keys


def list_gltf_animations(path) -> list[tuple[str, float, int]]:
    """``(name, duration_s, num_keys)`` of every animation of the file (num_keys: the most keys of a channel)."""
    doc = _load(path)
    out = []
    for i, anim in enumerate(doc.gltf.animations or []):
        t0, t1, keys = _anim_range(doc, anim)
        out.append((_anim_name(anim, i), t1 - t0, keys))
    return out


def _pick_animation(doc: _Doc, animation) -> int:
    anims = doc.gltf.animations or []
    if not anims:
        raise FileFormatError(doc.path, "has no animations")
    names = [_anim_name(a, i) for i, a in enumerate(anims)]
    if animation is None:
        return 0
    if isinstance(animation, (int, np.integer)) and not isinstance(animation, bool):
        if -len(anims) <= animation < len(anims):
            return int(animation) % len(anims)
        raise FileFormatError(doc.path, f"animation index {animation} out of range; animations: {names}")
    if animation in names:
        return names.index(animation)
    raise FileFormatError(doc.path, f"no animation named {animation!r}; animations: {names}")


def _sample_sampler(doc: _Doc, smp, times: np.ndarray, path: str, where: str) -> np.ndarray:
    inp = doc.accessor(smp.input)[:, 0]
    out = doc.accessor(smp.output)
    interp = (smp.interpolation or "LINEAR").upper()
    K = inp.size
    cubic = interp == "CUBICSPLINE"
    if K == 0 or out.shape[0] != K * (3 if cubic else 1):
        raise FileFormatError(doc.path, f"{where}: {K} key times and {out.shape[0]} output values "
                                        f"do not match ({interp})")
    if cubic:
        a, v, b = out[0::3], out[1::3], out[2::3]  # in-tangent, value, out-tangent
    else:
        v = out
    if K == 1:
        return np.repeat(v[:1], len(times), 0)
    if interp == "STEP":
        k = np.clip(np.searchsorted(inp, times, side="right") - 1, 0, K - 1)
        return v[k]
    i = np.clip(np.searchsorted(inp, times, side="right") - 1, 0, K - 2)
    dt = inp[i + 1] - inp[i]
    u = np.clip((times - inp[i]) / np.where(dt > 0, dt, 1.0), 0.0, 1.0)
    if interp == "LINEAR":
        if path == "rotation":
            return slerp_quaternions_np(v[i], v[i + 1], u)
        return v[i] * (1 - u[:, None]) + v[i + 1] * u[:, None]
    if cubic:
        u2, u3 = u * u, u * u * u
        h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2
        res = (h00[:, None] * v[i] + (h10 * dt)[:, None] * b[i] + h01[:, None] * v[i + 1]
               + (h11 * dt)[:, None] * a[i + 1])
        if path == "rotation":
            res /= np.clip(np.linalg.norm(res, axis=1, keepdims=True), 1e-12, None)
        return res
    raise FileFormatError(doc.path, f"{where}: unknown interpolation {interp!r} (LINEAR, STEP, CUBICSPLINE)")


def _sample(doc: _Doc, a: int, fps: float):
    """Sample frame times and world transforms (T, N, 4, 4) of all nodes (file units)."""
    anim = doc.gltf.animations[a]
    t0, t1, _ = _anim_range(doc, anim)
    T = int(np.floor((t1 - t0) * fps + 1e-6)) + 1
    times = t0 + np.arange(T) / fps
    N = len(doc.gltf.nodes)
    channels: dict[int, dict[str, np.ndarray]] = {}
    for c, ch in enumerate(anim.channels):
        tgt = ch.target
        if tgt is None or tgt.node is None or tgt.path not in ("translation", "rotation", "scale"):
            continue  # morph weights and extension targets (KHR_animation_pointer) are not used
        if not 0 <= tgt.node < N or not 0 <= ch.sampler < len(anim.samplers):
            raise FileFormatError(doc.path, f"animation {a} channel {c}: node {tgt.node} / sampler {ch.sampler} "
                                            "does not exist")
        where = f"animation {_anim_name(anim, a)!r} channel {c} ({doc.name(tgt.node)}.{tgt.path})"
        val = _sample_sampler(doc, anim.samplers[ch.sampler], times, tgt.path, where)
        need = 4 if tgt.path == "rotation" else 3
        if val.shape[1] != need:
            raise FileFormatError(doc.path, f"{where}: {val.shape[1]} components, expected {need}")
        channels.setdefault(int(tgt.node), {})[tgt.path] = val
    local = np.broadcast_to(doc.rest_local, (T, N, 4, 4)).copy()
    for n, chs in channels.items():
        t, q, s = doc.node_trs(n)
        local[:, n] = trs_matrix(chs.get("translation", t[None]), chs.get("rotation", q[None]),
                                 chs.get("scale", s[None]))
    return times, doc.worlds(local)


def sample_gltf_animation(path, animation=None, fps: float = 30.0):
    """Sample an animation: ``(times (T,), world (T, N, 4, 4))`` of *all* nodes, in file units.

    This is the file's own pose (what a viewer shows); glTF joint matrices are ``world[:, joint] @ IBM``.
    """
    doc = _load(path)
    return _sample(doc, _pick_animation(doc, animation), float(fps))


def read_gltf_motion(path, mapping=None, fps: float = 30.0, animation=None) -> Motion:
    """An animation of a skinned glTF/GLB as a canonical :class:`Motion` (cm, Y up).

    The animation (name or index; default the first) is sampled at ``fps`` from its first to its last
    key; world transforms of the joints (every ancestor node's transform included) are converted to cm
    as the rig is (see :mod:`meshret.io.gltf`) and then to canonical rotations relative to the bind pose.
    ``motion.skeleton``, ``motion.rig`` and ``motion.joint_map`` are set.

    Raises:
        FileFormatError: unreadable file, no skin, no animations or an unknown animation.
        JointMappingError: the rig cannot be mapped.
    """
    path = Path(path)
    doc = _load(path)
    if not doc.gltf.animations:
        raise FileFormatError(path, "has no animations (no 'animations' in the file)")
    fps = float(fps)
    if not fps > 0:
        raise FileFormatError(path, f"fps must be positive, got {fps}")
    a = _pick_animation(doc, animation)
    data = _rig_data(doc)
    jmap = map_joints(data.rig.names, data.rig.parents, mapping, where=str(path))
    rig = straighten_rig(data.rig, arm_rest_turns(data.rig, jmap))  # poses read against a T-posed bind
    _, world = _sample(doc, a, fps)
    glob = rigid_cm(world[:, data.joint_nodes], data.unit)
    rot, root = canonical_pose_from_globals(glob, rig, jmap)
    motion = Motion(root, rot, fps, name=_anim_name(doc.gltf.animations[a], a), source=str(path))
    motion.skeleton = canonical_skeleton_from_rig(rig, jmap)
    motion.rig = rig
    motion.joint_map = jmap
    return motion
