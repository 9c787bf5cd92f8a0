"""A fast flat-shaded triangle artist for matplotlib (Agg): one C call per mesh, no Path objects.

:func:`meshret.render.mesh.draw_mesh` builds a ``PolyCollection``: one ``Path`` per triangle and a
data-limit pass over all of them, about 130 ms per 12k-triangle mesh at 480x540 px. Here the same
projection, shading (flat, ``0.35 + 0.65 |n · l|`` with the head light of ``draw_mesh``) and
back-to-front order (painter's algorithm) go to ``renderer.draw_gouraud_triangles`` with one colour
repeated at the three corners of every triangle: about 30 ms for the same mesh, with no seams
between triangles. :class:`FlatTriangles` keeps its arrays between frames; set new ones with
:meth:`FlatTriangles.set_mesh`.
"""

from __future__ import annotations

import numpy as np
from matplotlib.artist import Artist

from .mesh import view_matrix

LIGHT = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])


def shade_triangles(vertices, faces, view="front", color=(0.75, 0.78, 0.85), face_colors=None, alpha: float = 1.0,
                    select=None) -> tuple[np.ndarray, np.ndarray]:
    """Projected, shaded and depth-sorted triangles.

    Args:
        vertices: (V, 3) cm; faces: (F, 3).
        view: a :data:`meshret.render.mesh.VIEWS` name or a yaw in degrees.
        color: the base RGB; face_colors: optional (F, 3) RGB per face.
        alpha: opacity of every triangle.
        select: optional (F,) bool, only these faces.

    Returns:
        ``(tri, rgba)``: (n, 3, 2) screen triangles, back to front, and (n, 3, 4) corner colours.
    """
    v = np.asarray(vertices, dtype=np.float64) @ view_matrix(view).T
    f = np.asarray(faces)
    base = (np.asarray(face_colors, dtype=np.float64) if face_colors is not None
            else np.broadcast_to(np.asarray(color, dtype=np.float64), (len(f), 3)))
    if select is not None:
        f, base = f[select], base[select]
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    shade = 0.35 + 0.65 * np.clip(np.abs(n @ LIGHT), 0, 1)
    rgba = np.empty((len(f), 4))
    rgba[:, :3] = np.clip(base * shade[:, None], 0, 1)
    rgba[:, 3] = alpha
    order = np.argsort(tri[:, :, 2].mean(1), kind="stable")
    return (np.ascontiguousarray(tri[order][:, :, :2]),
            np.ascontiguousarray(np.repeat(rgba[order][:, None, :], 3, axis=1)))


class FlatTriangles(Artist):
    """Triangles in data coordinates, drawn in order with one colour each (set with :meth:`set_mesh`)."""

    def __init__(self, tri: np.ndarray | None = None, rgba: np.ndarray | None = None, zorder: float = 1.0):
        super().__init__()
        self._tri, self._rgba = tri, rgba
        self.set_zorder(zorder)

    def set_mesh(self, tri: np.ndarray | None, rgba: np.ndarray | None = None) -> None:
        self._tri, self._rgba = tri, rgba
        self.stale = True

    def draw(self, renderer) -> None:
        if not self.get_visible() or self._tri is None or len(self._tri) == 0:
            return
        gc = renderer.new_gc()
        if self.axes is not None:
            gc.set_clip_rectangle(self.axes.bbox)
        renderer.draw_gouraud_triangles(gc, self._tri, self._rgba, self.axes.transData.frozen())
        gc.restore()
        self.stale = False


def draw_flat_mesh(ax, vertices, faces, **kwargs) -> FlatTriangles:
    """Add a :class:`FlatTriangles` of a mesh to ``ax`` (keyword arguments of :func:`shade_triangles`)."""
    art = FlatTriangles(*shade_triangles(vertices, faces, **kwargs))
    ax.add_artist(art)
    return art
