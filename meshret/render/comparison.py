"""Source / retargeted comparison frames: posed meshes, highlights, a fixed camera and panel drawing.

The pieces :mod:`meshret.render.video` (side-by-side clips) and :mod:`meshret.render.sheet` (contact
sheets) are built from:

- :func:`prepare_comparison` poses both characters on the chosen frames (linear blend skinning,
  :func:`meshret.metrics.posing.pose_vertices`) and computes the highlights;
- :func:`camera_limits` frames one panel for the whole clip (a bounding box over every chosen frame,
  widened to the panel's aspect), so nothing jumps from frame to frame;
- :func:`draw_panel` draws one character at one frame on a matplotlib axes (flat-shaded
  orthographic painter's algorithm with the shading of :func:`meshret.render.mesh.draw_mesh`, through
  the faster :class:`meshret.render.triangles.FlatTriangles`; three-quarter view);
- :func:`figure_to_array` reads the Agg canvas back as an (H, W, 3) ``uint8`` image.

Highlights (``highlight=True``):

- **penetration**, red faces on both bodies: the faces with a vertex among the arm vertices inside
  the body (:func:`meshret.metrics.penetration.penetration`, winding numbers, the capped body of
  :func:`~meshret.metrics.penetration.split_body` built from the rest mesh);
- **lost contacts** (:mod:`meshret.render.contacts`), from the semantically consistent sensors
  (``paper`` layout): a source contact of a hand sensor drifted apart by more than half an arm
  radius in the target. A hand sensor with a lost pair is drawn as an orange dot on the target,
  with a thin orange line to the body sensor of its worst pair, and as a green dot (with its source
  partner) on the source.

Clips and frame choice are in :mod:`meshret.render.frames`.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch

from .contacts import _sensor_set, _split, lost_contacts, posed_sensor_points, sensor_groups
from .frames import align_clips, select_frames
from .mesh import view_matrix

BODY_COLOR = (0.75, 0.78, 0.85)
PENETRATION_COLOR = (0.92, 0.08, 0.08)
LOST_TARGET_COLOR = (1.0, 0.55, 0.0)
LOST_SOURCE_COLOR = (0.05, 0.72, 0.2)
DEFAULT_VIEW = "three_quarter"



@dataclass
class PosedClip:
    """One character posed on the chosen frames, with its highlights.

    Attributes:
        character: the :class:`meshret.Character`.
        vertices: (F, V, 3) float32 skinned vertices, cm.
        penetrating: (F, V) bool arm vertices inside the body (all False without highlights).
        ratio: (F,) penetration ratio (penetrating arm vertices over arm vertices; NaN without highlights).
        sensors: (F, S, 3) float32 posed sensors, cm (``None`` without highlights).
        label: the panel title.
    """

    character: object
    vertices: np.ndarray
    penetrating: np.ndarray
    ratio: np.ndarray
    sensors: np.ndarray | None
    label: str

    def face_colors(self, i: int) -> np.ndarray:
        """(F_faces, 3) RGB of frame ``i``: red where a face has a penetrating vertex."""
        faces = self.character.faces.numpy()
        col = np.tile(np.asarray(BODY_COLOR, dtype=np.float64), (len(faces), 1))
        pen = self.penetrating[i][faces].any(1)
        col[pen] = PENETRATION_COLOR
        return col


@dataclass
class Comparison:
    """Source and target posed on the same frames, with the lost-contact highlights.

    Attributes:
        frames: (F,) clip frame indices.
        fps: the clip's frame rate.
        source, target: the two :class:`PosedClip`.
        lost: (F, S) bool hand sensors whose source contact was lost in the target.
        partner: (F, S) body sensor of each lost hand sensor's worst pair (-1 elsewhere).
        in_contact: (F, S) bool hand sensors in contact in the source.
        highlight: whether highlights were computed.
    """

    frames: np.ndarray
    fps: float
    source: PosedClip
    target: PosedClip
    lost: np.ndarray
    partner: np.ndarray
    in_contact: np.ndarray
    highlight: bool = True

    def __len__(self) -> int:
        return int(len(self.frames))

    def caption(self, side: str, i: int) -> str:
        """``frame N · pen x.x % · lost k`` for panel ``side`` (``'source'`` or ``'target'``) at frame ``i``."""
        clip = self.source if side == "source" else self.target
        text = f"frame {int(self.frames[i])}"
        if self.highlight:
            text += f" · pen {100 * float(clip.ratio[i]):.1f}%"
            n = int(self.lost[i].sum())
            text += f" · lost {n}" if side == "target" else f" · contacts {int(self.in_contact[i].sum())}"
        return text


@contextmanager
def torch_threads(n: int | None):
    """Run a block with ``n`` torch CPU threads (``None``: leave as is), restoring the count after.

    The highlights are many small tensor operations; on a busy 2-core machine two threads were
    measured 7-30x slower than one (OpenMP threads wait on each other).
    """
    if n is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(before)


def prepare_comparison(source_char, source_clip, target_char, target_clip, frames=None, *, max_frames: int | None = 60,
                       highlight: bool = True, layout="paper", labels: tuple[str, str] | None = None,
                       threads: int | None = 1) -> Comparison:
    """Pose both characters on the selected frames and compute the highlights.

    Args:
        source_char, target_char: :class:`meshret.Character`.
        source_clip, target_clip: :class:`meshret.Motion` or ``(q, root[, fps])`` (see :func:`as_clip`);
            the target clip is resampled to the source's frame rate when both are Motions and differ,
            and both are cut to the shorter length.
        frames, max_frames: see :func:`select_frames`.
        highlight: compute penetration and lost contacts (off: plain meshes, faster).
        layout: the sensor layout used for contacts.
        labels: panel titles (default ``"<source> (source)"`` and ``"<target> (retargeted)"``).
        threads: torch threads for the work (see :func:`torch_threads`; ``None``: unchanged).
    """
    with torch_threads(threads):
        return _prepare(source_char, source_clip, target_char, target_clip, frames, max_frames, highlight, layout,
                        labels)


def _prepare(source_char, source_clip, target_char, target_clip, frames, max_frames, highlight, layout, labels):
    from ..metrics.penetration import penetration
    from ..metrics.posing import pose_vertices

    (Rs, rs, fps), (Rt, rt, _) = align_clips(source_clip, target_clip)
    idx = select_frames(Rs.shape[0], frames, max_frames)
    sel = torch.as_tensor(idx)
    labels = labels or (f"{source_char.name} (source)", f"{target_char.name} (retargeted)")
    clips = []
    for ch, R, root, label in ((source_char, Rs[sel], rs[sel], labels[0]), (target_char, Rt[sel], rt[sel], labels[1])):
        with torch.no_grad():
            verts = pose_vertices(ch, R, root)
        F, V = verts.shape[:2]
        if highlight:
            res = penetration(verts, ch.faces, ch.parts, ch.arm_radius, split=_split(ch))
            pen, ratio = res.mask.numpy(), res.ratio.numpy()
        else:
            pen, ratio = np.zeros((F, V), dtype=bool), np.full(F, np.nan)
        clips.append(PosedClip(ch, verts.numpy().astype(np.float32), pen, ratio, None, label))
    F = len(idx)
    empty = np.zeros((F, 0), dtype=bool)
    lost, partner, in_contact = empty, np.zeros((F, 0), dtype=np.int64), empty
    if highlight:
        ss, st = _sensor_set(source_char, layout), _sensor_set(target_char, layout)
        ps = posed_sensor_points(source_char, ss, Rs[sel], rs[sel])
        pt = posed_sensor_points(target_char, st, Rt[sel], rt[sel])
        obs, tar = sensor_groups(ss, layout)
        in_contact, lost, partner = lost_contacts(ps, pt, obs, tar, ss.valid & st.valid, float(source_char.arm_radius),
                                                  float(target_char.arm_radius))
        clips[0].sensors, clips[1].sensors = ps.numpy(), pt.numpy()
    return Comparison(idx, fps, clips[0], clips[1], lost, partner, in_contact, highlight)


# ----------------------------------------------------------------------------------------------------
# camera and drawing
def camera_limits(vertices: np.ndarray, aspect: float, view=DEFAULT_VIEW, pad: float = 0.06,
                  top_margin: float = 0.0) -> tuple[tuple[float, float], tuple[float, float]]:
    """``(xlim, ylim)`` framing every frame of ``vertices`` (F, V, 3) in a panel of width / height ``aspect``.

    The box over all frames (screen x and y of the view) gets ``pad`` of its height on every side
    and ``top_margin`` (a fraction of the panel height) free at the top for a caption, then the
    narrower side is widened about the centre to the panel's aspect.
    """
    v = vertices.reshape(-1, 3).astype(np.float64) @ view_matrix(view)[:2].T
    lo, hi = v.min(0), v.max(0)
    size = max(float(hi[1] - lo[1]), float(hi[0] - lo[0]) / max(aspect, 1e-6), 1.0)
    p = pad * size
    lo, hi = lo - p, hi + p
    height = float(hi[1] - lo[1]) / max(1e-6, 1.0 - top_margin)
    hi[1] = lo[1] + height
    width = float(hi[0] - lo[0])
    if width / height < aspect:
        c, width = 0.5 * (lo[0] + hi[0]), height * aspect
        lo[0], hi[0] = c - width / 2, c + width / 2
    else:
        cy, height = lo[1], width / aspect  # keep the feet where they are, grow upwards
        hi[1] = cy + height
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


def draw_panel(ax, clip: PosedClip, i: int, comparison: Comparison | None = None, side: str = "target",
               view=DEFAULT_VIEW, dot_size: float = 14.0, xray: float = 0.45) -> list:
    """Draw frame ``i`` of ``clip`` on ``ax`` (limits already set) with its highlights; returns the artists.

    Penetrating faces are red in the mesh and, as they mostly sit inside the body, drawn once more
    on top with opacity ``xray`` (0: not), so the part of the arm inside the body shows through.
    """
    from matplotlib.collections import LineCollection

    from .triangles import FlatTriangles, shade_triangles

    faces = clip.character.faces.numpy()
    pen = clip.penetrating[i][faces].any(1) if clip.penetrating.any() else None
    colors = clip.face_colors(i) if pen is not None else None
    body = FlatTriangles(*shade_triangles(clip.vertices[i], faces, view=view, color=BODY_COLOR, face_colors=colors),
                         zorder=1)
    ax.add_artist(body)
    artists = [body]
    if pen is not None and pen.any() and xray > 0:
        over = FlatTriangles(*shade_triangles(clip.vertices[i], faces, view=view, face_colors=colors, alpha=xray,
                                              select=pen), zorder=2)
        ax.add_artist(over)
        artists.append(over)
    if comparison is not None and comparison.highlight and clip.sensors is not None:
        lost = np.nonzero(comparison.lost[i])[0]
        if lost.size:
            M = view_matrix(view)[:2]
            pts = clip.sensors[i].astype(np.float64) @ M.T
            colour = LOST_TARGET_COLOR if side == "target" else LOST_SOURCE_COLOR
            partner = comparison.partner[i][lost]
            segs = np.stack([pts[lost], pts[partner]], 1)
            lines = LineCollection(segs, colors=[colour], linewidths=0.6, alpha=0.7, zorder=3)
            ax.add_collection(lines, autolim=False)
            artists.append(lines)
            artists.append(ax.scatter(pts[lost, 0], pts[lost, 1], s=dot_size, c=[colour], edgecolors="k",
                                      linewidths=0.3, zorder=4))
    return artists


def figure_to_array(fig) -> np.ndarray:
    """The figure's Agg canvas as an (H, W, 3) ``uint8`` array (a copy)."""
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
