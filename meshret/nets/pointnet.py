"""Masked PointNet (no T-Net) and the semantic-coordinate embedding shared by the encoders.

The paper (appendix C) uses PointNet-like encoders without the T-Net, since all inputs already live
in a canonical space, and embeds the bone index ``b`` of a sensor into 8 learned dimensions.

Choices made here (the paper leaves them open):

* The shared per-point MLP has ``layers`` linear layers; all but the last are
  ``Linear -> LayerNorm -> ReLU``, the last is a plain ``Linear`` to ``d_model`` so the pooled
  feature is signed. Widths ramp PointNet-style, ``min(d_model, 64 * 2**(i // 2))`` for layer ``i``
  (6 layers, d_model 256: 64, 64, 128, 128, 256, 256), the last always ``d_model``; pass ``widths``
  to choose them (for example ``[256] * 6``).
* Pooling is a masked max over the points. A set with no valid point pools to zeros (never
  ``-inf`` or NaN). Invalid inputs are zeroed before the MLP, so whatever they hold (even NaN)
  changes neither the output nor the gradients.
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn

NUM_BONES = 18
"""Bones of the canonical skeleton that carry sensors (bone index ``b`` in 0..17)."""

BONE_EMBED_DIM = 8


def default_widths(d_model: int, layers: int) -> list[int]:
    """PointNet-style widths ``min(d_model, 64 * 2**(i // 2))``; the last layer is ``d_model``."""
    if layers < 1:
        raise ValueError(f"a PointNet needs at least one layer, got layers={layers}")
    widths = [min(d_model, 64 * 2 ** (i // 2)) for i in range(layers)]
    widths[-1] = d_model
    return widths


def masked_max(x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Max over the point axis of the entries where ``mask`` is True; zeros where none is valid.

    Args:
        x: (..., N, C) features.
        mask: (..., N) bool, or None for all valid.

    Returns:
        (..., C)
    """
    if mask is None:
        return x.amax(dim=-2)
    pooled = x.masked_fill(~mask.unsqueeze(-1), float("-inf")).amax(dim=-2)
    return torch.where(mask.any(-1, keepdim=True), pooled, torch.zeros_like(pooled))


class PointNet(nn.Module):
    """Shared per-point MLP followed by a masked max-pool over the points.

    Args:
        in_dim: features per point.
        d_model: output width.
        layers: number of linear layers of the per-point MLP.
        widths: optional explicit widths (``layers`` entries, the last is the output width).

    Shapes:
        forward(x (..., N, in_dim), mask (..., N) bool or None) -> (..., d_model)
    """

    def __init__(self, in_dim: int, d_model: int = 256, layers: int = 6, widths: Sequence[int] | None = None):
        super().__init__()
        widths = list(widths) if widths is not None else default_widths(d_model, layers)
        if len(widths) != layers:
            raise ValueError(f"PointNet: {len(widths)} widths for {layers} layers")
        self.in_dim = in_dim
        self.d_model = widths[-1]
        mods: list[nn.Module] = []
        prev = in_dim
        for i, w in enumerate(widths):
            mods.append(nn.Linear(prev, w))
            if i < len(widths) - 1:
                mods += [nn.LayerNorm(w), nn.ReLU(inplace=True)]
            prev = w
        self.mlp = nn.Sequential(*mods)

    def point_features(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """(..., N, in_dim) -> (..., N, d_model) per-point features (invalid inputs zeroed first)."""
        if mask is not None:
            x = x.masked_fill(~mask.unsqueeze(-1), 0.0)
        return self.mlp(x)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        return masked_max(self.point_features(x, mask), mask)


class SemanticEmbedding(nn.Module):
    """Semantic coordinates ``(b, l, φ)`` -> ``[embed(b) (8), l, cos φ, sin φ]`` (11 features).

    ``b`` arrives as a float (it is stored with the other coordinates) and is rounded and clamped
    to 0..17 before the lookup, so garbage in invalid entries cannot index out of range.
    """

    out_dim = BONE_EMBED_DIM + 3

    def __init__(self, num_bones: int = NUM_BONES, dim: int = BONE_EMBED_DIM):
        super().__init__()
        self.num_bones = num_bones
        self.bone = nn.Embedding(num_bones, dim)
        self.out_dim = dim + 3

    def bone_index(self, b: torch.Tensor) -> torch.Tensor:
        b = torch.nan_to_num(b.detach(), nan=0.0)
        return b.round().clamp(0, self.num_bones - 1).long()

    def embed_bone(self, b: torch.Tensor) -> torch.Tensor:
        """(...,) float or long bone indices -> (..., dim)."""
        return self.bone(self.bone_index(b))

    def forward(self, b: torch.Tensor, l: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
        """(...,) each -> (..., 11)."""
        return torch.cat([self.embed_bone(b), l[..., None], torch.cos(phi)[..., None], torch.sin(phi)[..., None]], -1)


def sinusoidal_encoding(n: int, d: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """(n, d) sinusoidal positional encoding (Vaswani et al.)."""
    pos = torch.arange(n, device=device, dtype=torch.float32)[:, None]
    i = torch.arange(0, d, 2, device=device, dtype=torch.float32)
    freq = torch.exp(-math.log(10000.0) * i / d)
    pe = torch.zeros(n, d, device=device)
    pe[:, 0::2] = torch.sin(pos * freq)
    pe[:, 1::2] = torch.cos(pos * freq)[:, : d // 2]
    return pe.to(dtype)
