"""DMI encoder: the source interaction field D_A -> per-frame features H_A^f (paper §3.4, app. C).

For every interaction group (one encoder each, as in appendix C):

1. per-sensor PointNet: each observer k of each frame is a point cloud of its M_g target pairs,
   point features ``[geo (F), embed(b_i), embed(b_j), l_i, l_j, cos φ_i, sin φ_i, cos φ_j, sin φ_j]``
   masked by the field's validity -> H^s (B, T, K_g, d_model);
2. per-frame PointNet over the K_g observer latents (an observer with no valid pair is masked)
   -> (B, T, d_model).

The group outputs are concatenated in the order of ``groups`` and mapped by a Linear to
(B, T, d_model).

``field_dim`` is P, the last axis of ``values``: its last 6 entries are the semantic coordinates
``b_i, b_j, l_i, l_j, φ_i, φ_j`` and the first ``F = P - 6`` are the geometric part: the DMI vector
d in cm (P = 9, divided by the source height when ``scale_by_height``, the default for F = 3) or
the height-normalised distance of the distance-matrix ablation (P = 7, used as is).

Memory: the per-sensor stage sees B·T·Σ K_g·M_g points (32 × 30 × 8320 ≈ 8 M at the paper's
sizes), whose activations do not fit a CPU's memory. ``chunk_points`` runs that stage in chunks of
about that many points, each under activation checkpointing while gradients are on (recomputed in
the backward pass); ``None`` (default) runs it in one piece.
"""

from __future__ import annotations

import functools
from typing import Mapping, Sequence

import torch
from torch import nn
from torch.utils.checkpoint import checkpoint

from ..errors import InvalidValueError
from ..fields.base import field_part
from ..registry import ENCODERS
from .pointnet import PointNet, SemanticEmbedding

DMI_GROUPS: tuple[str, ...] = ("left_arm", "right_arm", "left_leg", "right_leg")


@ENCODERS.register("dmi_pointnet")
class DMIEncoder(nn.Module):
    """Per-sensor then per-frame masked PointNets, one pair of them per interaction group.

    Args:
        d_model: width.
        layers: PointNet layers of each stage (paper: 6).
        field_dim: P (9 for ``dmi``, 7 for ``distance_matrix``).
        groups: group names, in the order their latents are concatenated.
        scale_by_height: divide the geometric part by the source height (default: when P - 6 = 3).
        widths: optional explicit PointNet widths (both stages; the last entry is always d_model).
        chunk_points: run the per-sensor stage in checkpointed chunks of about this many points.
        embedding: a :class:`SemanticEmbedding` to share (a new one if None).

    Shapes:
        forward(field: {group: obj with .values (B, T, K_g, M_g, P), .validity (B, T, K_g, M_g)},
        height (B,)) -> (B, T, d_model)
    """

    def __init__(self, d_model: int = 256, layers: int = 6, field_dim: int = 9,
                 groups: Sequence[str] = DMI_GROUPS, scale_by_height: bool | None = None,
                 widths: Sequence[int] | None = None, chunk_points: int | None = None,
                 embedding: SemanticEmbedding | None = None):
        super().__init__()
        if field_dim < 7:
            raise ValueError(f"field_dim must be at least 7 (geometric part + 6 semantic coordinates), got {field_dim}")
        self.field_dim = field_dim
        self.geo_dim = field_dim - 6
        self.scale_by_height = self.geo_dim == 3 if scale_by_height is None else bool(scale_by_height)
        self.groups = list(groups)
        self.chunk_points = chunk_points
        self.embedding = embedding if embedding is not None else SemanticEmbedding()
        if widths is not None:  # hidden widths are free; the last layer of each stage is d_model
            widths = [*list(widths)[:-1], d_model]
        pair_dim = self.geo_dim + 2 * self.embedding.out_dim
        self.per_sensor = nn.ModuleDict({g: PointNet(pair_dim, d_model, layers, widths) for g in self.groups})
        self.per_frame = nn.ModuleDict({g: PointNet(d_model, d_model, layers, widths) for g in self.groups})
        self.out = nn.Linear(d_model * len(self.groups), d_model)

    def pair_features(self, values: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
        """(..., M, P), (...,) per-observer scale -> (..., M, P - 6 + 22) point features."""
        F = self.geo_dim
        geo = values[..., :F]
        if self.scale_by_height:
            geo = geo / scale[..., None, None]
        sem = values[..., F:F + 6]
        emb = self.embedding
        return torch.cat([
            geo, emb.embed_bone(sem[..., 0]), emb.embed_bone(sem[..., 1]), sem[..., 2:4],
            torch.cos(sem[..., 4:6]), torch.sin(sem[..., 4:6]),
        ], dim=-1)

    def _sensor_latent(self, encoder: PointNet, values, valid, scale):
        values = values.masked_fill(~valid.unsqueeze(-1), 0.0)  # garbage (NaN) in invalid pairs is dropped
        return encoder(self.pair_features(values, scale), valid)

    def encode_group(self, name: str, values: torch.Tensor, valid: torch.Tensor, height: torch.Tensor) -> torch.Tensor:
        """(B, T, K, M, P), (B, T, K, M), (B,) -> (B, T, d_model)."""
        if values.shape[-1] != self.field_dim:
            raise InvalidValueError(
                f"DMI encoder: group {name!r} has field values with P = {values.shape[-1]}, "
                f"the encoder was built with field_dim = {self.field_dim}")
        B, T, K, M, P = values.shape
        valid = valid.bool()
        scale = height.to(values.dtype).reshape(B, 1, 1).expand(B, T, K)
        fn = functools.partial(self._sensor_latent, self.per_sensor[name])
        if self.chunk_points is None:
            h = fn(values, valid, scale)
        else:
            v, m, s = values.reshape(B * T * K, M, P), valid.reshape(B * T * K, M), scale.reshape(B * T * K)
            step = max(1, self.chunk_points // max(M, 1))
            parts = []
            for i in range(0, v.shape[0], step):
                args = (v[i:i + step], m[i:i + step], s[i:i + step])
                if torch.is_grad_enabled():
                    parts.append(checkpoint(fn, *args, use_reentrant=False))
                else:
                    parts.append(fn(*args))
            h = torch.cat(parts, 0).reshape(B, T, K, -1)
        return self.per_frame[name](h, valid.any(-1))

    def forward(self, field: Mapping, height: torch.Tensor) -> torch.Tensor:
        missing = [g for g in self.groups if g not in field]
        if missing:
            raise InvalidValueError(
                f"DMI encoder: the field has no group(s) {missing}; it has {list(field)}")
        latents = [self.encode_group(g, field_part(field[g], "values"), field_part(field[g], "validity"), height)
                   for g in self.groups]
        return self.out(torch.cat(latents, dim=-1))
