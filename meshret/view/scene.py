"""What the viewer shows, as plain arrays: no viser here (the server in :mod:`meshret.view.server`
turns a :class:`ViewScene` into three.js objects).

A scene is one clip on two (or three) characters laid side by side along X: the source on its
performer, the result on the target and optionally Copy (the source's local rotations copied onto
the target) beside the result. Everything is posed once for every frame of the clip with the
evaluation code itself, :func:`meshret.render.comparison.prepare_comparison` (linear blend skinning,
the winding-number inside test of :mod:`meshret.metrics.penetration`, the source contacts and lost
contacts of the Contact Error's sensor pairs), so the viewer shows the same numbers as
``meshret render`` and ``meshret evaluate``.

Units: the viewer works in **metres** (three.js cameras and lights are tuned for it); meshret's
centimetres are divided by 100 here. Y is up, the characters face +Z.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

#: cm -> m
SCALE = 0.01
#: gap between neighbouring characters, m
GAP = 0.25


@dataclass
class ViewBody:
    """One skinned character and its clip, ready for a three.js skinned mesh.

    Attributes:
        key: scene name (``source``, ``result``, ``copy``).
        label: the title shown above it.
        vertices: (V, 3) float32 rest vertices, m (already shifted by ``offset``).
        faces: (F, 3) int32 triangles.
        weights: (V, N) float32 skin weights over the canonical joints.
        rest_joints: (N, 3) float32 rest joint positions, m (shifted); rest rotations are identity.
        bone_wxyz: (T, N, 4) float32 global joint rotations per frame (quaternion w, x, y, z).
        bone_positions: (T, N, 3) float32 global joint positions per frame, m (shifted).
        posed: (T, V, 3) float32 skinned vertices per frame, m (shifted): the overlays sit on them.
        inside: (T, V) bool arm vertices inside the rest of the body.
        ratio: (T,) share of arm vertices inside (the Penetration metric), 0..1.
        sensors: (T, S, 3) float32 posed sensors, m (shifted); valid: (S,) bool.
        offset: (3,) float32 the shift along X that puts it beside the others, m.
    """

    key: str
    label: str
    vertices: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    rest_joints: np.ndarray
    bone_wxyz: np.ndarray
    bone_positions: np.ndarray
    posed: np.ndarray
    inside: np.ndarray
    ratio: np.ndarray
    sensors: np.ndarray
    valid: np.ndarray
    offset: np.ndarray
    lost: np.ndarray | None = None
    partner: np.ndarray | None = None

    @property
    def num_frames(self) -> int:
        return int(self.bone_wxyz.shape[0])


@dataclass
class ViewScene:
    """A clip on the source and the target (and Copy), with per-frame curves.

    Attributes:
        title: one line naming the clip and the characters.
        fps: frames per second of the clip.
        source: the source :class:`ViewBody` (``None`` when only a result file is viewed).
        bodies: every body in display order (source first when present).
        contacts: (T, S) bool source hand sensors in contact (arm diameter), ``None`` without a source.
        curves: name -> (T,) per-frame curve (``penetration <key> %``, ``source contacts``,
            ``lost <key>``).
    """

    title: str
    fps: float
    bodies: list[ViewBody]
    source: ViewBody | None = None
    contacts: np.ndarray | None = None
    curves: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return self.bodies[0].num_frames

    def body(self, key: str) -> ViewBody | None:
        return next((b for b in self.bodies if b.key == key), None)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(3,), (3,) the box around every body over the whole clip, m."""
        lo = np.min([b.posed.reshape(-1, 3).min(0) for b in self.bodies], 0)
        hi = np.max([b.posed.reshape(-1, 3).max(0) for b in self.bodies], 0)
        return lo, hi


def matrices_to_wxyz(R: torch.Tensor) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (w, x, y, z) (roma's conversion)."""
    import roma

    xyzw = roma.rotmat_to_unitquat(torch.as_tensor(R, dtype=torch.float32))
    return torch.cat([xyzw[..., 3:], xyzw[..., :3]], -1).numpy().astype(np.float32)


def _global_pose(character, R: torch.Tensor, root: torch.Tensor):
    from ..kinematics import forward_kinematics

    sk = character.skeleton
    with torch.no_grad():
        g_rot, g_pos = forward_kinematics(R, root, sk.offsets, sk.parents)
    return g_rot, g_pos


def _body(key, label, character, clip, R, root, offset_x: float) -> ViewBody:
    offset = np.array([offset_x, 0.0, 0.0], dtype=np.float32)
    g_rot, g_pos = _global_pose(character, R, root)
    return ViewBody(
        key=key, label=label,
        vertices=(character.vertices.numpy() * SCALE + offset).astype(np.float32),
        faces=character.faces.numpy().astype(np.int32),
        weights=character.weights.numpy().astype(np.float32),
        rest_joints=(character.rest_joints.numpy() * SCALE + offset).astype(np.float32),
        bone_wxyz=matrices_to_wxyz(g_rot),
        bone_positions=(g_pos.numpy() * SCALE + offset).astype(np.float32),
        posed=(clip.vertices * SCALE + offset).astype(np.float32),
        inside=clip.penetrating.astype(bool),
        ratio=np.nan_to_num(clip.ratio.astype(np.float64)),
        sensors=(clip.sensors * SCALE + offset).astype(np.float32),
        valid=np.ones(clip.sensors.shape[1], dtype=bool),
        offset=offset,
    )


def _width(character) -> tuple[float, float]:
    x = character.vertices[:, 0].numpy() * SCALE
    return float(x.min()), float(x.max())


def build_scene(source_char, source_motion, target_char, result_motion, copy_motion=None, *, layout="paper",
                title: str | None = None, labels: tuple[str, str] = ("source", "result"),
                max_frames: int | None = None) -> ViewScene:
    """Pose the clip on every character and compute the highlights and curves.

    Args:
        source_char, target_char: :class:`meshret.Character`.
        source_motion: the clip on the source (a :class:`meshret.Motion`).
        result_motion: the retargeted clip on the target; ``copy_motion``: Copy on the target, or ``None``.
        layout: the sensor layout of the contacts (the metric's, ``paper``).
        max_frames: at most this many frames, evenly spread (``None``: every frame).

    Returns:
        A :class:`ViewScene` with ``source``, ``result`` (and ``copy``), laid out left to right.
    """
    from ..render.comparison import prepare_comparison
    from ..render.frames import align_clips, select_frames

    targets = [("result", result_motion)] + ([("copy", copy_motion)] if copy_motion is not None else [])
    comps = {}
    for key, motion in targets:
        comps[key] = prepare_comparison(source_char, source_motion, target_char, motion, None, max_frames=max_frames,
                                        layout=layout)
    T = min(len(c) for c in comps.values())
    (Rs, rs, fps), _ = align_clips(source_motion, result_motion)
    idx = torch.as_tensor(select_frames(Rs.shape[0], None, max_frames)[:T])
    # side by side: each body's rest width, a gap between neighbours, the source at x = 0
    chars = [source_char] + [target_char] * len(targets)
    xs, x = [], 0.0
    for i, ch in enumerate(chars):
        lo, hi = _width(ch)
        if i == 0:
            xs.append(0.0)
            x = hi
        else:
            xs.append(x + GAP - lo)
            x = xs[-1] + hi
    first = next(iter(comps.values()))
    src = _body("source", f"{source_char.name} ({labels[0]})", source_char,
                _cut(first.source, T), Rs[idx], rs[idx], xs[0])
    bodies = [src]
    curves = {"penetration source %": 100 * src.ratio}
    contacts = first.in_contact[:T]
    curves["source contacts"] = contacts.sum(1).astype(np.float64)
    for (key, motion), x0 in zip(targets, xs[1:]):
        comp = comps[key]
        (_, _, _), (Rt, rt, _) = align_clips(source_motion, motion)
        name = labels[1] if key == "result" else "Copy"
        b = _body(key, f"{target_char.name} ({name})", target_char, _cut(comp.target, T), Rt[idx], rt[idx], x0)
        b.lost, b.partner = comp.lost[:T], comp.partner[:T]
        bodies.append(b)
        curves[f"penetration {key} %"] = 100 * b.ratio
        curves[f"lost {key}"] = b.lost.sum(1).astype(np.float64)
    _set_valid(bodies, source_char, target_char, layout)
    title = title or f"{getattr(source_motion, 'name', 'clip')}: {source_char.name} -> {target_char.name}"
    return ViewScene(title, float(fps), bodies, src, contacts, curves)


def build_result_scene(target_char, result_motion, *, layout="paper", title: str | None = None,
                       max_frames: int | None = None) -> ViewScene:
    """A result on its own (``meshret view RESULT.glb`` without a source): the target and its penetration."""
    from ..render.comparison import prepare_comparison
    from ..render.frames import as_clip, select_frames

    comp = prepare_comparison(target_char, result_motion, target_char, result_motion, None, max_frames=max_frames,
                              layout=layout)

    R, root, fps = as_clip(result_motion)
    idx = torch.as_tensor(select_frames(R.shape[0], None, max_frames))
    b = _body("result", f"{target_char.name} (result)", target_char, comp.target, R[idx], root[idx], 0.0)
    _set_valid([b], target_char, target_char, layout)
    title = title or f"{getattr(result_motion, 'name', 'result')} on {target_char.name}"
    return ViewScene(title, float(fps), [b], None, None, {"penetration result %": 100 * b.ratio})


def _cut(clip, T):
    from dataclasses import replace

    return replace(clip, vertices=clip.vertices[:T], penetrating=clip.penetrating[:T], ratio=clip.ratio[:T],
                   sensors=clip.sensors[:T])


def _set_valid(bodies, source_char, target_char, layout) -> None:
    from ..sensors import extract_sensors

    vs = extract_sensors(source_char, layout).valid.numpy()
    vt = extract_sensors(target_char, layout).valid.numpy()
    for b in bodies:
        b.valid = vs if b.key == "source" else vt
