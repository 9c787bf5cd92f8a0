"""Geometry encoder F_g: rest-pose sensors of a character -> geometry latent H^g (paper §3.4).

Per-sensor feature C_i (23 numbers) = rest feature + semantic coordinates:

* position / character height (3): the rest position in cm divided by the height, so the feature
  is scale free while keeping where the sensor sits above the ground (feet near y = 0) and
  relative to the body's mid-plane; chosen over "relative to the root" because the hip height
  itself is informative about proportions;
* the tangent frame, rows normal, tangent, bitangent (9);
* ``[embed(b) (8), l, cos φ, sin φ]`` (11).

Appendix C: "a distinct Geometry Encoder for the body, head, arms, and legs". Sensors are split by
their part label: body = torso, head, arms = both arms, legs = both legs (left and right are told
apart by the bone embedding). Each PointNet pools its own valid sensors; the four latents are
concatenated and mapped by a Linear to the (B, d_model) geometry latent.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from ..registry import ENCODERS
from ..skeleton import PART_INDEX
from .pointnet import PointNet, SemanticEmbedding

#: Encoder name -> body parts it covers.
GEOMETRY_GROUPS: dict[str, tuple[str, ...]] = {
    "body": ("torso",),
    "head": ("head",),
    "arms": ("left_arm", "right_arm"),
    "legs": ("left_leg", "right_leg"),
}

REST_FEATURES = 12  # position (3) + frame (9)


@ENCODERS.register("geometry_pointnet")
class GeometryEncoder(nn.Module):
    """Separate masked PointNets for body, head, arms and legs over the rest-pose sensors.

    Args:
        d_model: latent width.
        layers: PointNet layers (paper: 6).
        widths: optional explicit PointNet widths.
        embedding: a :class:`SemanticEmbedding` to share with other encoders (a new one if None).

    Shapes:
        forward(sensors (B, S, 4, 3), valid (B, S) bool, coords (S, 3) or (B, S, 3),
        parts (S,) or (B, S) long, height (B,)) -> (B, d_model)
    """

    def __init__(self, d_model: int = 256, layers: int = 6, widths: Sequence[int] | None = None,
                 embedding: SemanticEmbedding | None = None):
        super().__init__()
        self.embedding = embedding if embedding is not None else SemanticEmbedding()
        in_dim = REST_FEATURES + self.embedding.out_dim
        self.groups = {name: [PART_INDEX[p] for p in parts] for name, parts in GEOMETRY_GROUPS.items()}
        self.encoders = nn.ModuleDict({name: PointNet(in_dim, d_model, layers, widths) for name in self.groups})
        self.out = nn.Linear(d_model * len(self.groups), d_model)

    def features(self, sensors: torch.Tensor, coords: torch.Tensor, height: torch.Tensor) -> torch.Tensor:
        """(B, S, 4, 3), (S | B,S, 3), (B,) -> (B, S, 23) per-sensor features C."""
        B, S = sensors.shape[:2]
        pos = sensors[..., 0, :] / height.to(sensors.dtype).reshape(B, 1, 1)
        frame = sensors[..., 1:, :].reshape(B, S, 9)
        coords = coords.to(sensors.dtype).expand(B, S, 3)
        sem = self.embedding(coords[..., 0], coords[..., 1], coords[..., 2])
        return torch.cat([pos, frame, sem], dim=-1)

    def forward(self, sensors, valid, coords, parts, height) -> torch.Tensor:
        B, S = sensors.shape[:2]
        valid = valid.bool()
        x = self.features(sensors, coords, height)  # invalid rows are zeroed inside the PointNets
        parts = parts.expand(B, S) if parts.dim() == 1 else parts
        pooled = []
        for name, ids in self.groups.items():
            in_group = torch.zeros_like(valid)
            for i in ids:
                in_group |= parts == i
            pooled.append(self.encoders[name](x, valid & in_group))
        return self.out(torch.cat(pooled, dim=-1))
