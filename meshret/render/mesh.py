"""Flat-shaded orthographic mesh drawing with matplotlib, headless (Agg), no GPU or display.

matplotlib's 3-D axes sort whole collections, not triangles, and are slow; here every triangle is
projected by hand (front, side or three-quarter view), sorted back to front (painter's algorithm),
shaded by its normal against a head light, and drawn as one ``PolyCollection``.
"""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

VIEWS = {"front": 0.0, "side": 90.0, "three_quarter": 35.0, "back": 180.0}


def view_matrix(view: str | float) -> np.ndarray:
    """(3, 3) rotation about Y turning the body; rows give screen x, screen y and depth (towards the viewer)."""
    yaw = math.radians(VIEWS.get(view, view) if isinstance(view, str) else view)
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def draw_mesh(ax, vertices, faces, *, view="front", color=(0.75, 0.78, 0.85), face_colors=None, offset=(0.0, 0.0),
              edge=False):
    """Draw a mesh on a 2-D axes.

    Args:
        vertices: (V, 3) cm; faces: (F, 3).
        face_colors: optional (F, 3) RGB per face (overrides ``color``).
        offset: screen-space shift (cm), to place several bodies side by side.
    """
    v = np.asarray(vertices, dtype=np.float64) @ view_matrix(view).T
    f = np.asarray(faces)
    tri = v[f]  # (F, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    light = np.array([0.3, 0.5, 0.8])
    light /= np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.clip(np.abs(n @ light), 0, 1)
    base = np.asarray(face_colors, dtype=np.float64) if face_colors is not None else np.broadcast_to(color, (len(f), 3))
    rgb = np.clip(base * shade[:, None], 0, 1)
    order = np.argsort(tri[:, :, 2].mean(1))
    polys = tri[order][:, :, :2] + np.asarray(offset)
    ax.add_collection(PolyCollection(polys, facecolors=rgb[order], edgecolors=rgb[order] if not edge else "k",
                                     linewidths=0.2))
    return v


def render_panels(panels, path, *, cols=None, size=3.0, dpi=100, title=None):
    """A grid of panels, each ``dict(vertices, faces, title, face_colors=None, view='front', points=None)``.

    ``points`` is an optional list of (P, 3) arrays with a colour: ``[(xyz, "red"), ...]`` drawn on top.
    """
    n = len(panels)
    cols = cols or min(n, 6)
    rows = int(math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(size * cols, size * 1.3 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
        ax.set_aspect("equal")
    for ax, p in zip(axes.ravel(), panels):
        view = p.get("view", "front")
        v = draw_mesh(ax, p["vertices"], p["faces"], view=view, face_colors=p.get("face_colors"))
        for xyz, colour in p.get("points", []):
            q = np.asarray(xyz, dtype=np.float64) @ view_matrix(view).T
            ax.scatter(q[:, 0], q[:, 1], s=4, c=colour, zorder=3)
        pad = 5
        ax.set_xlim(v[:, 0].min() - pad, v[:, 0].max() + pad)
        ax.set_ylim(v[:, 1].min() - pad, v[:, 1].max() + pad)
        ax.set_title(p.get("title", ""), fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    from ..atomic import atomic_write

    try:
        return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi))
    finally:
        plt.close(fig)
