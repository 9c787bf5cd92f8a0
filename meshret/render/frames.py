"""Clips and frames of a comparison: clip tuples as rotations and roots, frame choice and parsing."""

from __future__ import annotations

import numpy as np
import torch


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
