"""MeshRetNet F_r: (m_A, D_A, S_A, S_B) -> m_B (paper eq. 1 and §3.4).

Wiring: one geometry encoder (shared by both characters) gives H_A^g and H_B^g; the DMI encoder
gives H_A^f from the source field; the motion encoder gives the motion tokens; the transformer
(encoder over [H_B^g, H_A^f], decoder over [H_A^g, motion]) predicts Q̂_B as a residual on Q_A.
The bone embedding is shared by the geometry and DMI encoders (``share_embedding``), so the
semantic coordinates mean the same in both, as the paper intends them to link field and geometry.

Root translation (left open by the paper): an explicit rule, nothing learned,
``root_B = root_A · (hip_height_B / hip_height_A)`` for all three components (trajectory and
height scale with the leg length). See :func:`retarget_root`.

Sub-modules can be swapped through the ENCODERS registry with ``geometry``, ``dmi``, ``motion``
and ``transformer`` nodes ``{type: NAME, ...}``; ``d_model`` is filled in when a node leaves it out.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import torch
from torch import nn

from ..registry import ENCODERS
from .dmi_encoder import DMI_GROUPS
from .pointnet import SemanticEmbedding


def retarget_root(root_src: torch.Tensor, hip_src: torch.Tensor, hip_tgt: torch.Tensor) -> torch.Tensor:
    """(B, T, 3) cm, (B,), (B,) -> (B, T, 3): ``root_A · hip_B / hip_A``."""
    ratio = (hip_tgt.to(root_src.dtype) / hip_src.to(root_src.dtype)).reshape(-1, 1, 1)
    return root_src * ratio


def _build(node, default_type: str, defaults: dict, path: str, embedding=None) -> nn.Module:
    """Build a sub-module from an optional node; our own types get all defaults, others ``d_model``."""
    node = {} if node is None else ({"type": node} if isinstance(node, str) else dict(node))
    node.setdefault("type", default_type)
    own = node["type"] == default_type
    for k, v in (defaults if own else {"d_model": defaults["d_model"]}).items():
        node.setdefault(k, v)
    extra = {"embedding": embedding} if own and embedding is not None else {}
    return ENCODERS.build(node, path=path, **extra)


@ENCODERS.register("meshret")
class MeshRetNet(nn.Module):
    """The full retargeting network.

    Args:
        d_model: width of every latent (paper: 256).
        layers: transformer encoder and decoder layers (paper: 8).
        heads: attention heads (paper: 4).
        ff: transformer feed-forward width (paper: 256).
        pointnet_layers: layers of every PointNet (paper: 6).
        motion_layers: layers of the motion MLP.
        field_dim: P of the source field (9 for ``dmi``, 7 for ``distance_matrix``).
        groups: interaction groups the DMI encoder reads, in order.
        dropout: transformer dropout.
        positional: ``sinusoidal`` or ``learned``.
        chunk_points: checkpointed chunking of the DMI per-sensor stage (see ``DMIEncoder``).
        share_embedding: one bone embedding for the geometry and DMI encoders.
        geometry, dmi, motion, transformer: optional registry nodes replacing the default modules.

    Shapes (forward): q_src (B, T, 22, 6); root_src (B, T, 3) cm; field_src {group: obj with
    .values (B, T, K_g, M_g, P), .validity (B, T, K_g, M_g)}; sensors_src / sensors_tgt (B, S, 4, 3);
    valid_src / valid_tgt (B, S) bool; coords (S, 3); parts (S,) long; height_src / height_tgt (B,)
    cm; hip_src / hip_tgt (B,) cm rest hip heights. Returns ``{"q": (B, T, 22, 6), "root": (B, T, 3)}``.
    """

    def __init__(self, d_model: int = 256, layers: int = 8, heads: int = 4, ff: int = 256, pointnet_layers: int = 6,
                 motion_layers: int = 3, field_dim: int = 9, groups: Sequence[str] = DMI_GROUPS,
                 dropout: float = 0.1, positional: str = "sinusoidal", chunk_points: int | None = None,
                 share_embedding: bool = True, geometry: Mapping | str | None = None, dmi: Mapping | str | None = None,
                 motion: Mapping | str | None = None, transformer: Mapping | str | None = None):
        super().__init__()
        emb = SemanticEmbedding() if share_embedding else None
        self.geometry = _build(geometry, "geometry_pointnet", {"d_model": d_model, "layers": pointnet_layers},
                               "geometry", emb)
        self.dmi = _build(dmi, "dmi_pointnet", {"d_model": d_model, "layers": pointnet_layers, "field_dim": field_dim,
                                                "groups": list(groups), "chunk_points": chunk_points}, "dmi", emb)
        self.motion = _build(motion, "motion_mlp", {"d_model": d_model, "layers": motion_layers}, "motion")
        self.transformer = _build(transformer, "meshret_transformer",
                                  {"d_model": d_model, "layers": layers, "heads": heads, "ff": ff,
                                   "dropout": dropout, "positional": positional}, "transformer")

    def forward(self, q_src, root_src, field_src, sensors_src, valid_src, sensors_tgt, valid_tgt, coords, parts,
                height_src, height_tgt, hip_src, hip_tgt) -> dict[str, torch.Tensor]:
        h_geo_src = self.geometry(sensors_src, valid_src, coords, parts, height_src)
        h_geo_tgt = self.geometry(sensors_tgt, valid_tgt, coords, parts, height_tgt)
        h_field = self.dmi(field_src, height_src)
        h_motion = self.motion(q_src, root_src, height_src)
        q = self.transformer(h_field, h_geo_tgt, h_motion, h_geo_src, q_src)
        return {"q": q, "root": retarget_root(root_src, hip_src, hip_tgt)}
