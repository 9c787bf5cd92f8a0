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
- **lost contacts**, from the semantically consistent sensors (``paper`` layout): a pair of a hand
  sensor ``k`` and a body sensor ``l`` (not on an arm) is a source contact where
  ``a = ‖s_k − s_l‖ / R_A < 2`` (closer than the source's arm diameter), and it is lost in the target
  where ``b − a > 0.5`` with ``b`` the same pair's distance over the target's arm radius ``R_B``
  (it drifted apart by more than half an arm radius). A hand sensor with a lost pair is drawn as an
  orange dot on the target, with a thin orange line to the body sensor of its worst pair, and as a
  green dot (with its source partner) on the source. Both sensors must be valid on both
  characters, as in :func:`meshret.metrics.contact.contact_distances`.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch

from ..metrics.contact import CONTACT_RADII
from .mesh import view_matrix

BODY_COLOR = (0.75, 0.78, 0.85)
PENETRATION_COLOR = (0.92, 0.08, 0.08)
LOST_TARGET_COLOR = (1.0, 0.55, 0.0)
LOST_SOURCE_COLOR = (0.05, 0.72, 0.2)
DEFAULT_VIEW = "three_quarter"

#: lost: the pair's distance grew by more than this many arm radii in the target
LOST_RADII = 0.5


# ----------------------------------------------------------------------------------------------------
# clips and frames
def as_clip(clip) -> tuple[torch.Tensor, torch.Tensor, float]:
    """``(R (T, N, 3, 3), root (T, 3), fps)`` from a :class:`meshret.Motion` or a ``(q, root[, fps])`` tuple.

    ``q`` may be (T, N, 6) 6D rotations or (T, N, 3, 3) matrices, with an optional leading batch
    dimension of 1, on any device (it is detached and moved to the CPU).
    """
    from ..rotations import rotation_6d_to_matrix

    if hasattr(clip, "matrices") and hasattr(clip, "root"):
        return clip.matrices().detach().cpu().float(), clip.root.detach().cpu().float(), float(clip.fps)
    q, root, *rest = clip
    fps = float(rest[0]) if rest else 30.0
    q = torch.as_tensor(q).detach().cpu().float()
    root = torch.as_tensor(root).detach().cpu().float()
    if (q.ndim == 4 and q.shape[-1] == 6 and q.shape[-2] != 3) or q.ndim == 5:
        if q.shape[0] != 1:
            raise ValueError(f"a clip holds one motion; got a batch of {q.shape[0]}")
        q = q[0]
    if root.ndim == 3:
        root = root[0]
    if q.shape[-1] == 6 and q.shape[-2] != 3:
        q = rotation_6d_to_matrix(q)
    if q.ndim != 4 or q.shape[-2:] != (3, 3) or root.shape != (q.shape[0], 3):
        raise ValueError(f"a clip needs rotations (T, N, 6) or (T, N, 3, 3) and root (T, 3); got "
                         f"{tuple(q.shape)} and {tuple(root.shape)}")
    return q, root, fps


def align_clips(source, target) -> tuple[tuple, tuple]:
    """Both clips as :func:`as_clip` tuples on the source's frame rate and the same number of frames."""
    Rs, rs, fs = as_clip(source)
    Rt, rt, ft = as_clip(target)
    if abs(fs - ft) > 1e-3 and hasattr(target, "resample"):
        Rt, rt, ft = as_clip(target.resample(fs))
    T = min(Rs.shape[0], Rt.shape[0])
    return (Rs[:T], rs[:T], fs), (Rt[:T], rt[:T], fs)


def select_frames(num_frames: int, frames=None, max_frames: int | None = 60) -> np.ndarray:
    """Frame indices to render.

    Args:
        num_frames: frames in the clip.
        frames: ``None`` (all), an int (that many, evenly spread), a ``slice``/``range`` or a sequence
            of indices (negative indices count from the end).
        max_frames: at most this many are kept, evenly spread over the selection (``None``: no limit).

    Raises:
        InvalidValueError: an index outside the clip, or nothing selected.
    """
    from ..errors import InvalidValueError

    if frames is None:
        idx = np.arange(num_frames)
    elif isinstance(frames, (int, np.integer)) and not isinstance(frames, bool):
        idx = np.unique(np.linspace(0, num_frames - 1, max(1, min(int(frames), num_frames))).round().astype(int))
    elif isinstance(frames, slice):
        idx = np.arange(num_frames)[frames]
    else:
        idx = np.asarray(list(frames), dtype=np.int64).reshape(-1)
        idx = np.where(idx < 0, idx + num_frames, idx)
        bad = idx[(idx < 0) | (idx >= num_frames)]
        if bad.size:
            raise InvalidValueError(f"frame {int(bad[0])} is outside the clip (0..{num_frames - 1})")
    if idx.size == 0:
        raise InvalidValueError(f"no frames selected (the clip has {num_frames})")
    if max_frames is not None and idx.size > max_frames:
        idx = idx[np.unique(np.linspace(0, idx.size - 1, int(max_frames)).round().astype(int))]
    return idx.astype(np.int64)


def parse_frames(spec: str | None):
    """A ``--frames`` value: ``START:STOP[:STEP]`` (a slice), ``I,J,K`` (indices) or ``N`` (N evenly spread)."""
    from ..errors import InvalidValueError

    if spec is None or spec == "":
        return None
    try:
        if ":" in spec:
            parts = [int(p) if p.strip() else None for p in spec.split(":")]
            if len(parts) > 3:
                raise ValueError
            return slice(*parts)
        if "," in spec:
            return [int(p) for p in spec.split(",") if p.strip()]
        return int(spec)
    except ValueError:
        raise InvalidValueError(f"--frames {spec!r}: expected START:STOP[:STEP], I,J,K or a count N") from None


# ----------------------------------------------------------------------------------------------------
# highlights
_SPLITS: dict[str, object] = {}


def _split(character):
    from ..metrics.penetration import split_body

    key = character.digest()
    if key not in _SPLITS:
        if len(_SPLITS) > 16:
            _SPLITS.clear()
        _SPLITS[key] = split_body(character.faces, character.parts, character.vertices)
    return _SPLITS[key]


def sensor_groups(sensor_set, layout="paper") -> tuple[torch.Tensor, torch.Tensor]:
    """Hand sensors (observers) and body sensors (targets, not on an arm) of a sensor set extracted
    with ``layout``, as the Contact Error metric picks them (by bone name in the layout's table)."""
    from ..sensors import as_layout
    from ..sensors.layouts import contact_sensor_groups

    return contact_sensor_groups(sensor_set.coords, sensor_set.part, as_layout(layout).bones)


def posed_sensor_points(character, sensor_set, R: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
    """(T, S, 3) posed sensor positions of a clip (cm); invalid sensors sit at the origin."""
    from ..sensors import pose_sensors

    sk = character.skeleton
    with torch.no_grad():
        out = pose_sensors(sensor_set.as_tensor(), sensor_set.weights, R[None], root[None], sk.offsets, sk.parents)
    return out[0, :, :, 0]


def lost_contacts(src_pts: torch.Tensor, tgt_pts: torch.Tensor, observers, targets, valid: torch.Tensor,
                  radius_src: float, radius_tgt: float,
                  lost: float = LOST_RADII) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame and hand sensor: in contact in the source, contact lost in the target, worst partner.

    The contact pairs are the Contact Error's (:func:`meshret.metrics.contact.contact_distances`,
    closer than :data:`~meshret.metrics.contact.CONTACT_RADII` arm radii in the source).

    Args:
        src_pts, tgt_pts: (T, S, 3) posed sensors of the source and the target, cm.
        observers, targets: hand and body sensor indices.
        valid: (S,) sensors valid on both characters.
        radius_src, radius_tgt: arm radii, cm.
        lost: a pair is lost where its distance grew by more than this many arm radii.

    Returns:
        ``in_contact`` (T, S) bool (hand sensors with a source contact), ``lost`` (T, S) bool (hand
        sensors with a lost contact pair) and ``partner`` (T, S) int (the body sensor of the pair
        that grew most, -1 where none was lost).
    """
    from ..metrics.contact import contact_distances

    obs = torch.as_tensor(observers, dtype=torch.int64)
    tar = torch.as_tensor(targets, dtype=torch.int64)
    T, S = src_pts.shape[:2]
    in_contact = np.zeros((T, S), dtype=bool)
    lost_mask = np.zeros((T, S), dtype=bool)
    partner = np.full((T, S), -1, dtype=np.int64)
    if obs.numel() == 0 or tar.numel() == 0:
        return in_contact, lost_mask, partner
    a, b, idx = contact_distances(src_pts, tgt_pts, obs, tar, valid, valid, radius_src, radius_tgt, return_index=True)
    frame, hand, body = idx[:, 1].numpy(), obs[idx[:, 2]].numpy(), tar[idx[:, 3]].numpy()
    in_contact[frame, hand] = True
    growth = (b - a).numpy()
    gone = growth > lost
    if gone.any():
        # the pair that grew most per (frame, hand sensor): sort by growth, keep each key's last
        f, h, t, g = frame[gone], hand[gone], body[gone], growth[gone]
        order = np.lexsort((g, h, f))
        f, h, t = f[order], h[order], t[order]
        last = np.ones(len(f), dtype=bool)
        last[:-1] = (f[1:] != f[:-1]) | (h[1:] != h[:-1])
        lost_mask[f[last], h[last]] = True
        partner[f[last], h[last]] = t[last]
    return in_contact, lost_mask, partner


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


def _sensor_set(character, layout):
    from ..sensors import extract_sensors

    return extract_sensors(character, layout)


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


def contact_scores(source_char, source_clip, target_char=None, target_clip=None, *, layout="paper",
                   what: str = "contact", parts: tuple[str, ...] | None = ("torso",)) -> np.ndarray:
    """(T,) per-frame score for picking frames.

    ``what='contact'``: the number of source contact pairs (hand sensor, body sensor closer than the
    arm diameter) with body sensors in ``parts`` (the torso by default: many when the hands rest on
    the torso or the arms are crossed, few for hands hanging against the thighs; ``None``: every
    body sensor). ``what='lost'``: the number of source contact pairs (any body sensor) lost in the
    target (needs the target).
    """
    from ..skeleton import PART_INDEX

    if what == "lost":
        if target_char is None:
            raise ValueError("contact_scores(what='lost') needs the target character and clip")
        (Rs, rs, _), (Rt, rt, _) = align_clips(source_clip, target_clip)
    else:
        Rs, rs, _ = as_clip(source_clip)
    ss = _sensor_set(source_char, layout)
    ps = posed_sensor_points(source_char, ss, Rs, rs)
    obs, tar = sensor_groups(ss, layout)
    if what == "contact" and parts:
        keep = torch.isin(ss.part[tar], torch.tensor([PART_INDEX[p] for p in parts]))
        tar = tar[keep]
    valid = ss.valid
    if what == "lost":
        st = _sensor_set(target_char, layout)
        pt = posed_sensor_points(target_char, st, Rt, rt)
        valid = valid & st.valid
    ok = valid[obs][:, None] & valid[tar][None, :] & (obs[:, None] != tar[None, :])
    out = np.zeros(ps.shape[0])
    for s in range(0, ps.shape[0], 128):
        a = torch.cdist(ps[s:s + 128, obs], ps[s:s + 128, tar]) / float(source_char.arm_radius)
        c = ok & (a < CONTACT_RADII)
        if what == "lost":
            b = torch.cdist(pt[s:s + 128, obs], pt[s:s + 128, tar]) / float(target_char.arm_radius)
            c = c & (b - a > LOST_RADII)
        out[s:s + 128] = c.sum((1, 2)).numpy()
    return out


def pick_frames(scores: np.ndarray, n: int) -> np.ndarray:
    """``n`` frames with high scores, spread out (at least ``T / (2n)`` apart), in time order.

    Frames with a zero score are used only when too few frames score; the rest is filled evenly.
    """
    T = len(scores)
    n = max(1, min(int(n), T))
    gap = max(1, T // (2 * n))
    chosen: list[int] = []
    for t in np.argsort(-scores, kind="stable"):
        if scores[t] <= 0 or len(chosen) == n:
            break
        if all(abs(int(t) - c) >= gap for c in chosen):
            chosen.append(int(t))
    for t in np.linspace(0, T - 1, n).round().astype(int):  # fill evenly
        if len(chosen) == n:
            break
        if all(abs(int(t) - c) >= max(1, gap // 2) for c in chosen):
            chosen.append(int(t))
    for t in range(T):  # tiny clips: anything not taken yet
        if len(chosen) == n:
            break
        if t not in chosen:
            chosen.append(t)
    return np.array(sorted(chosen), dtype=np.int64)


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
