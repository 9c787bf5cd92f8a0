"""Side-by-side videos of a source clip and its retargeted result, headless (matplotlib Agg, no GPU).

    from meshret.render.video import render_comparison
    render_comparison(mousey, angry, warrok, retargeted, "angry.gif")   # or .mp4

Both characters are drawn in a three-quarter view, flat shaded, each in its own panel with one
camera for the whole clip (see :mod:`meshret.render.comparison` for the framing and the
highlights: red arm faces inside the body, orange dots on the target's hand sensors whose source
contact was lost, green dots on the same sensors of the source).

Long clips are subsampled to ``max_frames`` evenly spread frames (60 by default) and played at
``fps`` (12 by default), so a subsampled clip plays faster than real time; every panel caption
gives the clip frame. The file type follows the extension of ``out``: ``.gif`` (Pillow, one shared
palette) or ``.mp4`` (H.264 through imageio-ffmpeg; when that is not installed the video is written
as a GIF beside it, with a warning saying so). Files are written atomically (temp file, then
``os.replace``); a missing output folder or an unknown extension fails with
:class:`~meshret.errors.FileFormatError` before any work, leaving nothing behind.

For training logs, :func:`clip_frames` renders a small clip to an array for ``wandb.Video``.
"""

from __future__ import annotations

import math
import time
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..atomic import atomic_write  # noqa: E402
from ..errors import FileFormatError  # noqa: E402
from .comparison import (DEFAULT_VIEW, LOST_SOURCE_COLOR, LOST_TARGET_COLOR, PENETRATION_COLOR,  # noqa: E402
                         Comparison, camera_limits, draw_panel, figure_to_array, prepare_comparison)

VIDEO_FORMATS = (".gif", ".mp4")
DEFAULT_FPS = 12.0
DEFAULT_PANEL = (480, 540)  # width, height in pixels, per character


def check_output(out, formats=VIDEO_FORMATS) -> Path:
    """The output path, after checking its extension and that its folder exists (FileFormatError if not)."""
    out = Path(out)
    if out.suffix.lower() not in formats:
        raise FileFormatError(out, f"unsupported output extension {out.suffix!r}; use {' or '.join(formats)}")
    if not out.parent.is_dir():
        raise FileFormatError(out, f"the output folder {out.parent} does not exist")
    return out


def ffmpeg_available() -> bool:
    """True when imageio can write MP4 (the ``imageio-ffmpeg`` package with its ffmpeg binary)."""
    try:
        import imageio_ffmpeg

        return bool(imageio_ffmpeg.get_ffmpeg_exe())
    except Exception:
        return False


def _shared_palette(frames: list[np.ndarray]):
    """One 256-colour palette for every frame (a sample of frames plus the highlight colours)."""
    from PIL import Image

    sample = [frames[i] for i in np.unique(np.linspace(0, len(frames) - 1, min(8, len(frames))).round().astype(int))]
    w = sample[0].shape[1]
    swatch = np.zeros((8, w, 3), dtype=np.uint8)
    cols = [PENETRATION_COLOR, LOST_TARGET_COLOR, LOST_SOURCE_COLOR, (0, 0, 0), (1, 1, 1)]
    for j, c in enumerate(cols):
        shade = np.linspace(0.35, 1.0, 16)
        for s, f in enumerate(shade):
            x0 = (j * 16 + s) * w // (len(cols) * 16)
            x1 = (j * 16 + s + 1) * w // (len(cols) * 16)
            swatch[:, x0:x1] = (np.asarray(c) * (f if j < 3 else 1.0) * 255).astype(np.uint8)
    mosaic = np.concatenate(sample + [swatch], 0)
    return Image.fromarray(mosaic).quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)


def write_gif(path, frames: list[np.ndarray], fps: float) -> Path:
    """Write RGB frames as a looping GIF with one shared palette (not atomic; see :func:`write_video`)."""
    from PIL import Image

    pal = _shared_palette(frames)
    ims = [Image.fromarray(f).quantize(palette=pal, dither=Image.Dither.NONE) for f in frames]
    ims[0].save(path, format="GIF", save_all=True, append_images=ims[1:], duration=int(round(1000.0 / fps)), loop=0,
                optimize=False, disposal=1)
    return Path(path)


def write_mp4(path, frames: list[np.ndarray], fps: float) -> Path:
    """Write RGB frames as H.264 MP4 (needs imageio-ffmpeg; not atomic, see :func:`write_video`)."""
    import imageio.v2 as imageio

    h, w = frames[0].shape[:2]
    with imageio.get_writer(str(path), format="FFMPEG", mode="I", fps=float(fps), codec="libx264", quality=7,
                            pixelformat="yuv420p", macro_block_size=1, ffmpeg_log_level="error") as wr:
        for f in frames:
            wr.append_data(np.ascontiguousarray(f[: h - h % 2, : w - w % 2]))
    return Path(path)


def write_video(out, frames: list[np.ndarray], fps: float = DEFAULT_FPS) -> Path:
    """Write frames to ``out`` by extension, atomically; MP4 without ffmpeg falls back to GIF (warns).

    Returns:
        The path written (``out``, or ``out`` with ``.gif`` for the fallback).
    """
    out = check_output(out)
    if not frames:
        raise ValueError("write_video: no frames")
    if out.suffix.lower() == ".mp4":
        if ffmpeg_available():
            return atomic_write(out, lambda tmp: write_mp4(tmp, frames, fps))
        gif = out.with_suffix(".gif")
        warnings.warn(f"{out}: MP4 needs ffmpeg (pip install imageio-ffmpeg), which is not available; "
                      f"writing a GIF instead: {gif}", RuntimeWarning, stacklevel=2)
        out = gif
    return atomic_write(out, lambda tmp: write_gif(tmp, frames, fps))


class ComparisonRenderer:
    """Renders the frames of a :class:`~meshret.render.comparison.Comparison` side by side.

    One figure is kept for all frames (only the mesh artists are replaced), each panel framed once
    for the whole clip.

    Args:
        comparison: the posed clips with their highlights.
        panel: (width, height) of one panel, pixels.
        view: the camera (a :data:`meshret.render.mesh.VIEWS` name or a yaw angle in degrees).
        captions: draw the panel titles and per-frame captions.
        legend: draw the colour legend under the target panel.
    """

    def __init__(self, comparison: Comparison, panel=DEFAULT_PANEL, view=DEFAULT_VIEW, captions: bool = True,
                 legend: bool = True, dpi: int = 100):
        self.c = comparison
        self.view = view
        w, h = int(panel[0]), int(panel[1])
        self.size = (2 * w, h)
        self.fig = plt.figure(figsize=(2 * w / dpi, h / dpi), dpi=dpi)
        self.fig.patch.set_facecolor("white")
        font = max(5.0, 9.0 * h / 540)
        self.font = font
        self.axes = []
        top = (2.6 * font * 1.4 / 72 * dpi) / h if captions else 0.0  # room for two caption lines
        bottom = (1.6 * font * 1.4 / 72 * dpi) / h if (captions and legend and comparison.highlight) else 0.0
        self.dot = max(4.0, 16.0 * h / 540)
        for k, clip in enumerate((comparison.source, comparison.target)):
            ax = self.fig.add_axes([k / 2, 0, 0.5, 1])
            ax.set_axis_off()
            xl, yl = camera_limits(clip.vertices, w / h, view, top_margin=top + bottom)
            ax.set_xlim(*xl)
            span = yl[1] - yl[0]
            ax.set_ylim(yl[0] - bottom * span, yl[1] - bottom * span)
            self.axes.append(ax)
        self.captions = []
        if captions:
            for k, clip in enumerate((comparison.source, comparison.target)):
                self.fig.text(k / 2 + 0.25, 0.985, clip.label, ha="center", va="top", fontsize=font, weight="bold")
                self.captions.append(self.fig.text(k / 2 + 0.25, 0.985 - 1.5 * font / 72 * dpi / h, "", ha="center",
                                                   va="top", fontsize=font * 0.9))
            if legend and comparison.highlight:
                y = 0.012
                items = (("arm inside body", PENETRATION_COLOR), ("lost contact (target)", LOST_TARGET_COLOR),
                         ("its source contact", LOST_SOURCE_COLOR))
                for j, (txt, col) in enumerate(items):
                    x = 0.5 + 0.02 + j * 0.16
                    self.fig.text(x, y, "■ ", color=col, fontsize=font * 0.9, ha="left", va="bottom")
                    self.fig.text(x + 0.013, y, txt, fontsize=font * 0.75, ha="left", va="bottom")
        self.fig.add_artist(matplotlib.lines.Line2D([0.5, 0.5], [0.02, 0.98], color="0.85", lw=0.8))

    def frame(self, i: int) -> np.ndarray:
        """(H, W, 3) uint8 image of the ``i``-th chosen frame."""
        artists = []
        for ax, side, clip in zip(self.axes, ("source", "target"), (self.c.source, self.c.target)):
            artists += draw_panel(ax, clip, i, self.c, side, self.view, self.dot)
        for side, txt in zip(("source", "target"), self.captions):
            txt.set_text(self.c.caption(side, i))
        img = figure_to_array(self.fig)
        for a in artists:
            a.remove()
        return img

    def frames(self, progress: bool = False) -> list[np.ndarray]:
        out = []
        for i in range(len(self.c)):
            out.append(self.frame(i))
            if progress and (i + 1) % 10 == 0:
                print(f"  rendered {i + 1}/{len(self.c)} frames", flush=True)
        return out

    def close(self) -> None:
        plt.close(self.fig)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def render_comparison(source_char, source_motion, target_char, target_motion, out, frames=None,
                      fps: float | None = None, highlight: bool = True, *, max_frames: int | None = 60,
                      panel=DEFAULT_PANEL, view=DEFAULT_VIEW, labels: tuple[str, str] | None = None,
                      layout="paper", progress: bool = False, stats: dict | None = None) -> Path:
    """Write a side-by-side video of a source clip (left) and its retargeted result (right).

    Args:
        source_char, target_char: :class:`meshret.Character`.
        source_motion: the clip on the source (a :class:`meshret.Motion` or ``(q, root[, fps])``).
        target_motion: the retargeted clip on the target (same forms; resampled to the source's fps
            when the frame rates differ, both cut to the shorter length).
        out: ``.gif`` or ``.mp4`` (MP4 without ffmpeg: a GIF beside it, with a warning).
        frames: which clip frames (None: all; an int N: N evenly spread; a slice, range or list);
            at most ``max_frames`` of them are kept, evenly spread.
        fps: playback rate (default 12).
        highlight: red penetrating arm faces, orange / green lost contacts (off: plain meshes).
        max_frames: the limit on rendered frames (``None``: no limit).
        panel: (width, height) pixels of each of the two panels.
        view: camera, ``"three_quarter"`` by default.
        labels: the two panel titles.
        layout: sensor layout for the contact highlights.
        stats: if a dict, filled with timings (``prepare_s``, ``render_ms_per_frame``, ``frames``).

    Returns:
        The path written.

    Raises:
        FileFormatError: unknown extension or missing output folder (checked before any work).
    """
    out = check_output(out)
    t0 = time.perf_counter()
    comp = prepare_comparison(source_char, source_motion, target_char, target_motion, frames, max_frames=max_frames,
                              highlight=highlight, layout=layout, labels=labels)
    t1 = time.perf_counter()
    with ComparisonRenderer(comp, panel, view) as r:
        images = r.frames(progress)
    t2 = time.perf_counter()
    path = write_video(out, images, fps or DEFAULT_FPS)
    if stats is not None:
        stats.update(prepare_s=t1 - t0, render_ms_per_frame=1000 * (t2 - t1) / len(images), frames=len(images),
                     write_s=time.perf_counter() - t2)
    return path


def clip_frames(source_char, q_src, root_src, target_char, q_pred, root_pred, max_frames: int = 16,
                height: int = 240, highlight: bool = True, view=DEFAULT_VIEW) -> np.ndarray:
    """A small side-by-side clip as an array, for logging one validation clip.

    The clip frames are taken evenly over the clip (``max_frames`` of them, all when shorter);
    panels are ``0.8 × height`` wide, captions and highlights as :func:`render_comparison`.

    Args:
        source_char, target_char: :class:`meshret.Character`.
        q_src, q_pred: (T, 22, 6) 6D rotations or (T, 22, 3, 3) matrices (a leading batch of 1 is
            dropped; any device, detached).
        root_src, root_pred: (T, 3) root positions, cm.
        max_frames: frames rendered (8-16 keeps it around a second or two on a CPU).
        height: pixel height (the width is ``2 × 0.8 × height``, rounded to even).
        highlight: penetration and lost-contact highlights (about 20 ms per frame per character).

    Returns:
        (F, H, W, 3) uint8. For wandb (which wants (F, C, H, W))::

            frames = clip_frames(src, q_src, root_src, tgt, q_pred, root_pred, max_frames=16)
            fps = max(1, round(clip_fps * len(frames) / T))   # real time; or a fixed 4-8
            wandb.log({"val/clip": wandb.Video(frames.transpose(0, 3, 1, 2), fps=fps, format="gif")})
    """
    comp = prepare_comparison(source_char, (q_src, root_src), target_char, (q_pred, root_pred), None,
                              max_frames=max_frames, highlight=highlight)
    h = int(height) + int(height) % 2
    w = int(math.ceil(0.8 * h / 2) * 2)
    with ComparisonRenderer(comp, (w, h), view, legend=False) as r:
        return np.stack(r.frames())
