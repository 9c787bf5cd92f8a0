"""The DMI encoder's fast arithmetic (:mod:`meshret.nets.dmi_encoder`, ``fast=True``): a max-pool over
each row's valid points of a point MLP, computed in cache-sized blocks, and the MLP itself run without
autograd into two reused buffers with the LayerNorm's centring folded into the Linear before it.

Same outputs as running the ``nn.Module`` stack and a masked max, up to float rounding. Why by hand:
PyTorch has no fused blocked point-MLP-then-max on CPU; what costs beyond the GEMMs is memory traffic
(see the encoder's docstring for the measured reasons).
"""

from __future__ import annotations

import torch
from torch import nn
from torch.utils.checkpoint import checkpoint


def pool_rows(points, mask: torch.Tensor, width: int, block_points: int, chunk_points: int | None = None,
               dtype: torch.dtype = torch.float32):
    """Max over each row's valid points of ``points(index)``, in blocks; zeros for rows with none.

    Args:
        points: ``(n,) long flat point indices (row · M + slot) -> (n, width)`` point features.
        mask: (R, M) bool validity of the points.
        width: feature width.
        block_points: about this many points per call of ``points`` (cache blocking).
        chunk_points: with gradients on, run the blocks in checkpointed chunks of about this many points.
        dtype: of the zeros returned when no row has a valid point.

    Returns:
        (R, width). Only valid points are computed: rows are taken in order of decreasing valid count,
        each row's valid slots first, and a block of rows evaluates as many slots as its fullest row
        has (a shorter row repeats its first valid slot there, which leaves its max unchanged). Rows
        with no valid point are never computed. No masked copy of the activations is made.
    """
    R, M = mask.shape
    counts = mask.sum(-1)
    rows = counts.nonzero().squeeze(1)
    if rows.numel() == 0:
        return torch.zeros(R, width, dtype=dtype, device=mask.device)
    rows = rows.index_select(0, torch.argsort(counts.index_select(0, rows), descending=True, stable=True))
    cnt = counts.index_select(0, rows)
    order = torch.argsort((~mask.index_select(0, rows)).to(torch.uint8), dim=-1, stable=True)  # valid slots first
    slots = torch.where(torch.arange(M, device=mask.device) < cnt[:, None], order, order[:, :1])
    flat = rows[:, None] * M + slots  # (n, M) point indices

    def run(flat_rows, cnt_rows):
        sizes, out, i = cnt_rows.tolist(), [], 0
        while i < len(sizes):
            m = sizes[i]  # the fullest row of this block (rows are sorted)
            step = max(1, block_points // m)
            out.append(points(flat_rows[i:i + step, :m].reshape(-1)).reshape(-1, m, width).amax(1))
            i += step
        return torch.cat(out, 0)

    if chunk_points is None:
        pooled = run(flat, cnt)
    else:
        step = max(1, chunk_points // max(M, 1))
        pooled = torch.cat([checkpoint(run, flat[i:i + step], cnt[i:i + step], use_reentrant=False)
                            for i in range(0, rows.numel(), step)], 0)
    return pooled.new_zeros((R, width)).index_copy(0, rows, pooled)


class Workspace:
    """Reused activation buffers for the no-grad path: two ping-pong flat buffers (a block's layers
    alternate between them), grown on demand. Fresh tensors per block would be fresh pages from the OS
    each time (glibc returns large freed blocks), which measured as costly as the GEMMs themselves."""

    def __init__(self):
        self._flat: dict[int, torch.Tensor] = {}

    def buffer(self, slot: int, n: int, c: int, like: torch.Tensor | None = None) -> torch.Tensor:
        """A contiguous (n, c) view of buffer ``slot`` (0 or 1)."""
        flat = self._flat.get(slot)
        if flat is None or flat.numel() < n * c:
            kw = {"dtype": like.dtype, "device": like.device} if like is not None else {}
            flat = self._flat[slot] = torch.empty(n * c, **kw)
        return flat[:n * c].view(n, c)


def is_layer_norm(m) -> bool:
    """A LayerNorm over the last axis only (the kind the plan folds)."""
    return isinstance(m, nn.LayerNorm) and len(m.normalized_shape) == 1


def mlp_plan(mods, centered: bool = False) -> list[tuple]:
    """The no-grad plan of a ``Linear`` / ``LayerNorm`` / ``ReLU`` stack.

    A LayerNorm's centring is folded into the Linear before it: ``(W - mean_rows W) x + (b - mean b)``
    is ``y - mean(y)`` in exact arithmetic, so the norm only needs ``|y_c|`` (one read) instead of a
    mean and a subtraction pass. ``centered``: the input of a leading LayerNorm is already centred
    (the caller folded it, as the semantic table does).
    """
    mods = list(mods)
    plan: list[tuple] = []
    for i, m in enumerate(mods):
        nxt = mods[i + 1] if i + 1 < len(mods) else None
        if isinstance(m, nn.Linear):
            w = m.weight
            b = m.bias if m.bias is not None else w.new_zeros(w.shape[0])
            if is_layer_norm(nxt):
                w, b = w - w.mean(0, keepdim=True), b - b.mean()
            plan.append(("linear", w.t(), b))
        elif is_layer_norm(m):
            prev = mods[i - 1] if i > 0 else None
            plan.append(("norm", m, isinstance(prev, nn.Linear) or (i == 0 and centered)))
        elif isinstance(m, nn.ReLU):
            plan.append(("relu",))
        else:
            plan.append(("module", m))
    return plan


def run_mlp(mods, h: torch.Tensor, ws: Workspace | None, plan: list[tuple] | None = None, first: int = 0) -> torch.Tensor:
    """A PointNet MLP (``Linear``, ``LayerNorm``, ``ReLU`` modules) on (n, C_in) points -> (n, C_out).

    ``ws`` None: the modules themselves (autograd). With a workspace (no grad): the same arithmetic
    (:func:`mlp_plan`, default ``mlp_plan(mods)``) into reused buffers, ``addmm(..., out=)`` and in-place
    norm / ReLU; ``first`` is the buffer slot ``h`` already occupies (the first layer writes to the other).
    """
    if ws is None:
        for m in mods:
            h = m(h)
        return h
    slot = first
    for step in (plan if plan is not None else mlp_plan(mods)):
        kind = step[0]
        if kind == "linear":
            slot = 1 - slot
            _, wt, b = step
            h = torch.addmm(b, h, wt, out=ws.buffer(slot, h.shape[0], wt.shape[1], h))
        elif kind == "norm":
            _, m, centered = step
            if not centered:
                h.sub_(h.mean(-1, keepdim=True))
            rstd = torch.linalg.vector_norm(h, 2, -1, keepdim=True).square_().div_(h.shape[-1]).add_(m.eps).rsqrt_()
            h.mul_(rstd)
            if m.weight is not None:
                torch.addcmul(m.bias, h, m.weight, out=h) if m.bias is not None else h.mul_(m.weight)
        elif kind == "relu":
            h.clamp_min_(0.0)
        else:
            h = step[1](h)
    return h
