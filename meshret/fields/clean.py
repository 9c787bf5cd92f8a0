"""Clean DMI targets: interpenetrating source pairs become contact pairs (beyond the paper's limitation).

A source whose hand sinks into the torso gives near pairs whose observer (the hand sensor ``i``) lies
*behind* the target sensor's surface: ``n_j · (p_i − p_j) < 0`` with ``n_j`` the target's outward normal.
The consistency loss would then ask the target body to sink too. For those pairs (near slots, within
``reach`` of each other) the component of ``d = t_i⁻¹ (p_j − p_i)`` along the observer's normal is
clamped to at least ``margin``, and the two tangential components are kept: the pair now says "the
torso point is just in front of the hand, here along its surface" — touching, not sinking.

Margin: 0.3 cm by default — about the thickness of skin sliding in linear blend skinning; with 0 the
target pose would sit exactly on the tangent plane and the LBS bulge of the next frame would dip
slightly inside, with more than ~1 cm a light touch (palm on chest) would float visibly.
"""

from __future__ import annotations

from collections import OrderedDict

import torch

from .base import FieldValue, GroupField, _gather_sensors


def penetrating_pairs(posed: torch.Tensor, group: GroupField, reach: torch.Tensor) -> torch.Tensor:
    """(B, T, K, M) bool: near pairs whose observer lies behind the target's surface within ``reach`` (B,) cm."""
    obs, tgt = group.observers.to(posed.device), group.targets.to(posed.device)
    p_i = posed[:, :, obs, 0][:, :, :, None, :]
    p_j = _gather_sensors(posed[:, :, :, 0], tgt)
    n_j = _gather_sensors(posed[:, :, :, 1], tgt)
    rel = p_i - p_j
    behind = (rel * n_j).sum(-1) < 0
    close = rel.norm(dim=-1) < reach.reshape(-1, 1, 1, 1).to(rel.dtype)
    near = group.near.to(posed.device)[None, None, None, :]
    return behind & close & near & group.validity


def clean_field(field: FieldValue, posed: torch.Tensor, reach: torch.Tensor, margin: float = 0.3) -> FieldValue:
    """The source field with interpenetrating pairs turned into contact pairs (DMI fields only).

    Args:
        field: the source's DMI field (``d_n`` is column 0).
        posed: (B, T, S, 4, 3) the source's posed sensors the field was computed from.
        reach: (B,) cm, how close a pair must be to count (e.g. two arm radii).
        margin: cm, the least height of the target above the observer's tangent plane after cleaning.
    """
    out: OrderedDict[str, GroupField] = OrderedDict()
    for name, g in field.items():
        pen = penetrating_pairs(posed, g, reach)
        values = g.values.clone()
        values[..., 0] = torch.where(pen, values[..., 0].clamp(min=margin), values[..., 0])
        out[name] = GroupField(values, values[..., : g.vectors.shape[-1]], g.validity, g.observers, g.targets, g.near)
    return FieldValue(out, field.columns, getattr(field, "coords", None))
