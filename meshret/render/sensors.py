"""Visual check of the sensors (and of one observer's DMI pairs), headless (matplotlib Agg).

    meshret inspect CHARACTER --sensors OUT.png [--motion CLIP.bvh --frame N]

Panels: the rest mesh from the front (x right, y up, as seen from the +Z side the character faces)
and from its left side (z right); valid sensors green with short normal ticks, invalid sensors red
crosses at their ray origins on the bone axis. With a motion: the posed body at ``frame`` from the
front and the side, posed sensors, and the pairs the DMI field selects for one observer sensor of
the left hand (nearest pairs blue, farthest orange).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from ..kinematics import forward_kinematics, skin, skinning_transforms
from ..sensors.scs import SensorSet, sensor_rays

_VIEWS = (("front", 0, 1), ("side", 2, 1))  # (name, horizontal axis, vertical axis)


def _observer(sensor_set: SensorSet, observers: torch.Tensor) -> int:
    """A valid left-hand observer (the palm-side sensor at mid hand if valid), as a position in ``observers``."""
    from ..sensors.bones import BONE_INDEX

    hand = BONE_INDEX.get("LeftHand", -1)
    best, best_score = 0, -1.0
    for k, i in enumerate(observers.tolist()):
        if not bool(sensor_set.valid[i]):
            continue
        b, l, phi = sensor_set.coords[i].tolist()
        score = (2.0 if int(b) == hand else 0.0) - abs(l - 0.5) - 0.1 * abs(math.cos(phi) - 1)
        if score > best_score:
            best, best_score = k, score
    return best


def render_sensors(character, sensor_set: SensorSet, path, motion=None, frame: int = 0, field=None,
                   dpi: int = 80) -> Path:
    """Write a PNG of the character's sensors (and, with a motion, one observer's DMI pairs).

    Args:
        character: the :class:`~meshret.character.Character` the sensors belong to.
        sensor_set: its :class:`~meshret.sensors.scs.SensorSet`.
        path: output ``.png``.
        motion: optional :class:`~meshret.motion.Motion` on the canonical skeleton.
        frame: frame of ``motion`` to draw.
        field: the pair field whose selection is drawn (default: ``DMIField()`` on the set's layout
            coordinates; its layout must be the sensor set's).
        dpi: resolution (the default keeps the file small).

    Returns:
        The path written.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    path = Path(path)
    verts = character.vertices.numpy()
    step = max(1, len(verts) // 4000)
    valid = sensor_set.valid.numpy()
    pts = sensor_set.points.numpy()
    normals = sensor_set.frames[:, 0].numpy()
    try:
        origins = sensor_rays(character, _layout_of(sensor_set))[0].numpy()
    except Exception:  # a custom layout that cannot be rebuilt: mark invalid sensors at the body centre
        origins = np.repeat(character.rest_joints[:1].numpy(), len(pts), 0)
    tick = 0.04 * float(character.height)

    n_panels = 4 if motion is not None else 2
    fig, axes = plt.subplots(1, n_panels, figsize=(3.6 * n_panels, 5.2))
    for ax, (name, h, v) in zip(axes[:2], _VIEWS):
        ax.scatter(verts[::step, h], verts[::step, v], s=0.3, c="0.8", linewidths=0, rasterized=True)
        seg = np.stack([pts[valid], pts[valid] + tick * normals[valid]], 1)
        for a, b in seg[:, :, [h, v]]:
            ax.plot([a[0], b[0]], [a[1], b[1]], c="tab:green", lw=0.5, alpha=0.6)
        ax.scatter(pts[valid, h], pts[valid, v], s=5, c="tab:green", label=f"valid {int(valid.sum())}")
        ax.scatter(origins[~valid, h], origins[~valid, v], s=14, c="tab:red", marker="x",
                   label=f"invalid {int((~valid).sum())} (ray origin)")
        ax.set_title(f"rest, {name}")
    axes[0].legend(loc="lower center", fontsize=7)

    if motion is not None:
        _draw_posed(character, sensor_set, motion, frame, field, axes[2:], step)

    for ax in axes:
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"{character.name}: {sensor_set.num_valid}/{sensor_set.num_sensors} valid sensors "
                 f"({sensor_set.layout.split('-')[0]})", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _layout_of(sensor_set: SensorSet):
    from ..sensors.layouts import CoordsLayout

    return CoordsLayout(sensor_set.coords, name="render")


def _draw_posed(character, sensor_set, motion, frame, field, axes, step):
    from ..fields import DMIField
    from ..sensors.fk import pose_sensors

    frame = int(frame) % motion.num_frames
    rot = motion.matrices()[frame:frame + 1][None]
    root = motion.root[frame:frame + 1][None]
    skel = character.skeleton
    grot, gpos = forward_kinematics(rot[0, 0], root[0, 0], skel.offsets, skel.parents)
    A_r, A_t = skinning_transforms(grot, gpos, skel.rest_positions)
    verts = skin(character.vertices, character.weights, A_r, A_t).numpy()
    posed = pose_sensors(sensor_set.as_tensor(), sensor_set.weights, rot, root, skel.offsets, skel.parents)
    field = field if field is not None else DMIField(layout=None)
    parts = sensor_set.part
    sel = field.select(posed, sensor_set.valid[None], parts=parts)
    group = sel.groups.get("left_arm") or next(iter(sel.groups.values()))
    k = _observer(sensor_set, group.observers)
    i = int(group.observers[k])
    tgt = group.targets[0, 0, k].numpy()
    ok = group.valid[0, 0, k].numpy()
    near = group.near.numpy()
    p = posed[0, 0, :, 0].numpy()
    valid = sensor_set.valid.numpy()
    for ax, (name, h, v) in zip(axes, _VIEWS):
        ax.scatter(verts[::step, h], verts[::step, v], s=0.3, c="0.8", linewidths=0, rasterized=True)
        ax.scatter(p[valid, h], p[valid, v], s=3, c="tab:green", alpha=0.5)
        for m, j in enumerate(tgt):
            if not ok[m]:
                continue
            ax.plot([p[i, h], p[j, h]], [p[i, v], p[j, v]], lw=0.6, alpha=0.8,
                    c="tab:blue" if near[m] else "tab:orange")
        ax.scatter(p[i, h], p[i, v], s=30, c="k", marker="*", zorder=5)
        ax.set_title(f"frame {frame}, {name}")
    axes[0].plot([], [], c="tab:blue", label=f"nearest {field.n_near}/part")
    axes[0].plot([], [], c="tab:orange", label=f"farthest {field.n_far}/part")
    axes[0].scatter([], [], c="k", marker="*", label=f"observer {i} (b,l,φ) = "
                    f"({int(sensor_set.coords[i, 0])}, {float(sensor_set.coords[i, 1]):.2f}, "
                    f"{float(sensor_set.coords[i, 2]):.2f})")
    axes[0].legend(loc="lower center", fontsize=7)
