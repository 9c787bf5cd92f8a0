"""Interaction losses: the DMI cosine consistency (paper §3.4) and the distance-matrix ablation.

Fields are ``{group: obj}`` with ``.vectors`` (B, T, K_g, M_g, 3) (``dmi``), ``.values``
(B, T, K_g, M_g, P) and ``.validity`` (B, T, K_g, M_g) bool. The pair mask c is the predicted
field's validity (it already includes both characters' valid sensors, M_tgt ⊂ M_src), and-ed
with the source field's validity for safety. Invalid entries are zeroed first, so NaN there
cannot leak into values or gradients.
"""

from __future__ import annotations

from typing import Sequence

import torch

from ..errors import ConfigError
from ..fields.base import field_part
from ..registry import LOSSES
from .base import Loss


def _groups(loss: Loss, src, pred, groups: Sequence[str] | None):
    names = list(groups) if groups is not None else list(pred)
    missing = [g for g in names if g not in src or g not in pred]
    if missing:
        raise ConfigError(f"loss {getattr(loss, 'name', type(loss).__name__)!r}: group(s) {missing} missing from "
                          f"field_src ({list(src)}) or field_pred ({list(pred)})")
    for g in names:
        c = field_part(pred[g], "validity").bool() & field_part(src[g], "validity").bool()
        yield src[g], pred[g], c


@LOSSES.register("dmi")
class DMIConsistencyLoss(Loss):
    """``−Σ c · cos(d_A, d̂_B) / Σ c`` over all pairs of all groups, frames and batch items.

    The paper writes ``−(1/T) Σ_t Σ_k Σ_l c cos``, a sum over the K·L pairs that grows with the
    field size; here the sum is divided by the number of valid pairs instead, so the loss is the
    mean cosine over valid pairs, in [−1, 1] (−1: every pair keeps its direction), whatever K, L
    and the validity. No valid pair gives 0. Norms use ``sqrt(|d|² + eps²)``, so zero-length vectors
    give a cosine of 0 and finite gradients.

    ctx keys: ``field_src`` (D_A), ``field_pred`` (D̂_B).
    """

    keys = ("field_src", "field_pred")

    def __init__(self, weight: float = 1.0, eps: float = 1e-6, groups: Sequence[str] | None = None):
        super().__init__(weight)
        self.eps = float(eps)
        self.groups = groups

    def forward(self, ctx):
        num, den = 0.0, 0.0
        for a, b, c in _groups(self, self.get(ctx, "field_src"), self.get(ctx, "field_pred"), self.groups):
            va = field_part(a, "vectors").masked_fill(~c[..., None], 0.0)
            vb = field_part(b, "vectors").masked_fill(~c[..., None], 0.0)
            eps2 = self.eps ** 2
            cos = (va * vb).sum(-1) / (torch.sqrt(va.pow(2).sum(-1) + eps2) * torch.sqrt(vb.pow(2).sum(-1) + eps2))
            num = num + (cos * c).sum()
            den = den + c.sum()
        if not torch.is_tensor(num):
            raise ConfigError("loss 'dmi': the fields have no groups")
        return -num / torch.clamp(den, min=1)


@LOSSES.register("dm")
class DistanceMatrixLoss(Loss):
    """Distance-matrix ablation: mean ``|D_A − D̂_B|`` (L1; ``norm="l2"`` for squared) over valid pairs.

    Reads ``values[..., 0]``, the pair distance divided by each character's own height, of the
    ``distance_matrix`` fields. No valid pair gives 0.

    ctx keys: ``field_src``, ``field_pred``.
    """

    keys = ("field_src", "field_pred")

    def __init__(self, weight: float = 1.0, norm: str = "l1", groups: Sequence[str] | None = None):
        super().__init__(weight)
        if norm not in ("l1", "l2"):
            raise ConfigError(f"loss 'dm': norm must be 'l1' or 'l2', got {norm!r}")
        self.norm = norm
        self.groups = groups

    def forward(self, ctx):
        num, den = 0.0, 0.0
        for a, b, c in _groups(self, self.get(ctx, "field_src"), self.get(ctx, "field_pred"), self.groups):
            da = field_part(a, "values")[..., 0].masked_fill(~c, 0.0)
            db = field_part(b, "values")[..., 0].masked_fill(~c, 0.0)
            diff = (da - db).abs() if self.norm == "l1" else (da - db).pow(2)
            num = num + diff.sum()
            den = den + c.sum()
        if not torch.is_tensor(num):
            raise ConfigError("loss 'dm': the fields have no groups")
        return num / torch.clamp(den, min=1)
