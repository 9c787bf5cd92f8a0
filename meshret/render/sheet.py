"""Contact sheets: a PNG grid of a few frames, the source on top and the retargeted target below.

    from meshret.render.sheet import render_contact_sheet
    render_contact_sheet(mousey, angry, warrok, retargeted, "docs/retarget_mousey_warrok.png")

Every panel is one frame in a three-quarter view with the highlights of
:mod:`meshret.render.comparison` (red: arm faces inside the body, drawn see-through on top;
orange: target hand sensors whose source contact was lost, with a line to the body sensor they
left; green: the same sensors on the source) and a caption: the clip frame and that frame's
penetration ratio (and, on the target, the number of lost hand sensors). Each row keeps one scale
and one vertical framing for all its panels, centred on each frame's body.

Which frames (``frames=None``): ``pick="contact"`` (default) takes the ``n`` frames with the most
source hand-body sensor contact pairs (hands on the torso, arms crossed), at least ``T / 2n``
frames apart, evenly spread frames filling in when the clip has too few; ``"lost"`` ranks by the
pairs lost in the target instead; ``"uniform"`` spreads them evenly.
The PNG is quantised to 256 colours (``palette=True``) to keep it small, and written atomically.
"""

from __future__ import annotations

import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .comparison import (DEFAULT_VIEW, LOST_SOURCE_COLOR, LOST_TARGET_COLOR, PENETRATION_COLOR,  # noqa: E402
                         draw_panel, figure_to_array, prepare_comparison, torch_threads)
from .contacts import contact_scores  # noqa: E402
from .frames import align_clips, pick_frames, select_frames  # noqa: E402
from .mesh import view_matrix  # noqa: E402
from ..atomic import atomic_write  # noqa: E402
from .video import check_output  # noqa: E402

DEFAULT_SHEET_PANEL = (240, 300)


def _row_limits(vertices: np.ndarray, aspect: float, view, pad: float = 0.06, top: float = 0.0):
    """Per-frame ``(xlim, ylim)`` of one row: one scale and one vertical range, each frame centred in x."""
    v = vertices.astype(np.float64) @ view_matrix(view)[:2].T  # (F, V, 2)
    lo, hi = v.min(1), v.max(1)  # (F, 2)
    y0, y1 = float(lo[:, 1].min()), float(hi[:, 1].max())
    width = float((hi[:, 0] - lo[:, 0]).max())
    size = max(y1 - y0, width / aspect, 1.0)
    p = pad * size
    height = (size + 2 * p) / max(1e-6, 1.0 - top)
    w = height * aspect
    ybot = y0 - p - max(0.0, (height * (1 - top) - (y1 - y0 + 2 * p)) / 2)
    out = []
    for f in range(v.shape[0]):
        cx = 0.5 * float(lo[f, 0] + hi[f, 0])
        out.append(((cx - w / 2, cx + w / 2), (ybot, ybot + height)))
    return out


def sheet_frames(source_char, source_motion, target_char, target_motion, frames=None, n: int = 6,
                 pick: str = "contact", layout="paper") -> np.ndarray:
    """The clip frames a contact sheet shows (see the module docstring for ``pick``)."""
    from ..errors import InvalidValueError

    (Rs, rs, fps), tgt = align_clips(source_motion, target_motion)
    T = Rs.shape[0]
    if frames is not None:  # a list: those frames; a slice, range or count: n of them, evenly spread
        return select_frames(T, frames, None if isinstance(frames, (list, tuple, np.ndarray)) else int(n))
    if pick == "uniform":
        return select_frames(T, int(n), None)
    if pick not in ("contact", "lost"):
        raise InvalidValueError(f"pick={pick!r}: expected 'contact', 'lost' or 'uniform'")
    with torch_threads(1):
        scores = contact_scores(source_char, (Rs, rs, fps), target_char, tgt, layout=layout, what=pick)
    return pick_frames(scores, n)


def render_contact_sheet(source_char, source_motion, target_char, target_motion, out, frames=None, n: int = 6,
                         highlight: bool = True, *, pick: str = "contact", panel=DEFAULT_SHEET_PANEL,
                         view=DEFAULT_VIEW, labels: tuple[str, str] | None = None, title: str | None = None,
                         layout="paper", palette: bool = True, dpi: int = 100, stats: dict | None = None,
                         copy_motion=None) -> Path:
    """Write a PNG grid: ``n`` frames of the source clip (top row) and the retargeted clip (bottom row).

    Args:
        source_char, target_char: :class:`meshret.Character`.
        source_motion, target_motion: :class:`meshret.Motion` (or ``(q, root[, fps])``) on each.
        out: the ``.png`` path (its folder must exist).
        frames: explicit clip frames (a list: all of them are drawn; a slice, range or count: ``n`` of
            them, evenly spread), or None to pick ``n`` (see ``pick``).
        n: frames to pick when ``frames`` is None.
        highlight: penetration and lost-contact highlights.
        pick: ``"contact"``, ``"lost"`` or ``"uniform"`` (see the module docstring).
        panel: (width, height) pixels per panel.
        view: camera (three-quarter by default).
        labels: row titles (default ``"<source> (source)"``, ``"<target> (retargeted)"``).
        title: an optional line above the grid.
        palette: quantise to 256 colours (smaller file).
        stats: if a dict, filled with ``frames``, ``prepare_s`` and ``render_s``.
        copy_motion: another clip on the target (e.g. Copy, the source's rotations on it), drawn as a
            middle row on the same frames with its own highlights: Copy beside the retargeting.

    Returns:
        The path written.

    Raises:
        FileFormatError: not a ``.png`` or a missing folder (checked before any work).
    """
    out = check_output(out, (".png",))
    t0 = time.perf_counter()
    idx = sheet_frames(source_char, source_motion, target_char, target_motion, frames, n, pick, layout)
    comp = prepare_comparison(source_char, source_motion, target_char, target_motion, idx, max_frames=None,
                              highlight=highlight, layout=layout, labels=labels)
    middle = ()
    if copy_motion is not None:
        middle = (prepare_comparison(source_char, source_motion, target_char, copy_motion, idx, max_frames=None,
                                     highlight=highlight, layout=layout,
                                     labels=(comp.source.label, f"{target_char.name} (Copy)")),)
    t1 = time.perf_counter()
    img = draw_sheet(comp, panel, view, title, dpi, middle=middle)
    t2 = time.perf_counter()

    def write(tmp):
        from PIL import Image

        im = Image.fromarray(img)
        if palette:
            im = im.quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
        im.save(tmp, format="PNG", optimize=True)

    path = atomic_write(out, write)
    if stats is not None:
        stats.update(frames=len(idx), prepare_s=t1 - t0, render_s=t2 - t1, size=img.shape[:2])
    return path


def sheet_size(n: int, panel=DEFAULT_SHEET_PANEL, title: str | None = None, highlight: bool = True, dpi: int = 100,
               margins: bool = False, rows: int = 2):
    """``(width, height)`` in pixels of a sheet of ``n`` frames and ``rows`` rows (both even); with
    ``margins``, also ``(left, head, foot)``: the row-title strip, the title strip and the legend strip."""
    pw, ph = int(panel[0]), int(panel[1])
    line = max(5.0, 8.0 * ph / 300) * 1.45 / 72 * dpi
    left = int(round(1.6 * line))
    head = int(round(1.3 * line)) if title else 0
    foot = int(round(1.5 * line)) if highlight else 0
    W, H = left + int(n) * pw, head + int(rows) * ph + foot
    W, H = W + W % 2, H + H % 2
    return (W, H, (left, head, foot)) if margins else (W, H)


def draw_sheet(comp, panel=DEFAULT_SHEET_PANEL, view=DEFAULT_VIEW, title: str | None = None,
               dpi: int = 100, middle: tuple = ()) -> np.ndarray:
    """The contact sheet of a prepared :class:`~meshret.render.comparison.Comparison` as an (H, W, 3) uint8 image.

    ``middle``: more Comparisons of the same source and frames whose target rows are drawn between the
    source row and ``comp``'s target row (e.g. Copy above the retargeting)."""
    N = len(comp)
    pw, ph = int(panel[0]), int(panel[1])
    font = max(5.0, 8.0 * ph / 300)
    line = font * 1.45 / 72 * dpi  # pixels per text line
    rows = [("source", comp.source, comp)] + [("target", m.target, m) for m in middle] + [("target", comp.target, comp)]
    W, H, (left, head, foot) = sheet_size(N, panel, title, comp.highlight, dpi, margins=True, rows=len(rows))
    fig = plt.figure(figsize=(W / dpi, H / dpi), dpi=dpi)
    fig.patch.set_facecolor("white")
    cap = 1.25 * line / ph  # caption room at the top of a panel
    try:
        for r, (side, clip, row_comp) in enumerate(rows):
            limits = _row_limits(clip.vertices, pw / ph, view, top=cap)
            y = H - head - (r + 1) * ph
            fig.text((left * 0.45) / W, (y + ph / 2) / H, clip.label, rotation=90, ha="center", va="center",
                     fontsize=font, weight="bold")
            for i in range(N):
                ax = fig.add_axes([(left + i * pw) / W, y / H, pw / W, ph / H])
                ax.set_axis_off()
                ax.set_xlim(*limits[i][0])
                ax.set_ylim(*limits[i][1])
                draw_panel(ax, clip, i, row_comp, side, view, dot_size=max(3.0, 9.0 * ph / 300))
                ax.text(0.5, 0.99, row_comp.caption(side, i), transform=ax.transAxes, ha="center", va="top",
                        fontsize=font * 0.85)
        if title:
            fig.text(0.5, 1 - 0.15 * head / H, title, ha="center", va="top", fontsize=font * 1.1, weight="bold")
        if comp.highlight:
            items = (("arm inside the body (see-through)", PENETRATION_COLOR),
                     ("target hand sensor whose source contact was lost (line: to the body sensor it left)",
                      LOST_TARGET_COLOR), ("the same sensor in the source", LOST_SOURCE_COLOR))
            x = left / W
            for txt, col in items:
                fig.text(x, 0.3 * foot / H, "■", color=col, fontsize=font, ha="left", va="bottom")
                fig.text(x + 1.2 * font / W * dpi / 72, 0.3 * foot / H, txt, fontsize=font * 0.85, ha="left",
                         va="bottom")
                x += (len(txt) * 0.52 * font * 0.85 / 72 * dpi + 3.0 * font / 72 * dpi) / W
        for k in range(1, N):
            x = (left + k * pw) / W
            fig.add_artist(matplotlib.lines.Line2D([x, x], [foot / H, 1 - head / H], color="0.9", lw=0.6))
        for r in range(1, len(rows)):
            y = (foot + (len(rows) - r) * ph) / H
            fig.add_artist(matplotlib.lines.Line2D([left / W, 1], [y, y], color="0.8", lw=0.8))
        return figure_to_array(fig)
    finally:
        plt.close(fig)
