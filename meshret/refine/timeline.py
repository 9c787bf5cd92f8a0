"""The time axis of refinement: a smooth correction over a clip's frames (cubic B-spline knots), a
low-pass over its knots, and fields / pair selections restricted to a range of frames.
"""

from __future__ import annotations

import torch


def spline_basis(T: int, spacing: int) -> torch.Tensor:
    """(T, n) uniform cubic B-spline weights of ``n`` knots spaced ``spacing`` frames over ``T`` frames.

    The correction ``basis @ delta`` is twice continuously differentiable in time: unlike linear
    interpolation between knots it adds no acceleration spikes at the knots (joint jitter). Knots
    beyond the ends are clamped to the first / last one, so the end frames move freely.
    """
    n = max(2, -(-(T - 1) // spacing) + 1)
    u = torch.arange(T, dtype=torch.float64) * (n - 1) / max(T - 1, 1)
    k = u.floor().clamp(max=n - 2)
    f = u - k
    w = torch.stack([(1 - f) ** 3, 3 * f ** 3 - 6 * f ** 2 + 4, -3 * f ** 3 + 3 * f ** 2 + 3 * f + 1, f ** 3], 1) / 6
    idx = (k.long()[:, None] + torch.arange(-1, 3)).clamp(0, n - 1)
    basis = torch.zeros(T, n, dtype=torch.float64)
    basis.scatter_add_(1, idx, w)
    return basis.float()


def slice_selection(selection, frames: slice):
    """A :class:`~meshret.fields.base.PairSelection` restricted to ``frames`` (its (B, T, ...) tensors)."""
    from dataclasses import replace

    groups = type(selection.groups)((k, replace(g, targets=g.targets[:, frames], valid=g.valid[:, frames]))
                                    for k, g in selection.groups.items())
    return replace(selection, groups=groups)


def slice_field(value, frames: slice):
    """A :class:`~meshret.fields.base.FieldValue` restricted to ``frames``."""
    from dataclasses import replace

    groups = type(value.groups)((k, replace(g, values=g.values[:, frames], vectors=g.vectors[:, frames],
                                            validity=g.validity[:, frames], targets=g.targets[:, frames]))
                                for k, g in value.groups.items())
    return type(value)(groups, value.columns)


def lowpass(knots: torch.Tensor, passes: int) -> torch.Tensor:
    """(n, ...) knot values filtered ``passes`` times with [1/4, 1/2, 1/4] (the ends kept)."""
    d = knots
    for _ in range(passes if len(d) > 2 else 0):
        d = torch.cat([d[:1], 0.25 * d[:-2] + 0.5 * d[1:-1] + 0.25 * d[2:], d[-1:]])
    return d
