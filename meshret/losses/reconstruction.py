"""Reconstruction loss L_rec = ||Q̂_B − Q_A||² (paper §3.4).

ctx keys: ``q_pred`` (B, T, 22, 6), ``q_src`` (B, T, 22, 6). Value: the squared L2 norm of each
joint's 6D difference, averaged over B, T and the 22 joints.
"""

from __future__ import annotations

from ..registry import LOSSES
from .base import Loss


@LOSSES.register("rec")
class ReconstructionLoss(Loss):
    keys = ("q_pred", "q_src")

    def forward(self, ctx):
        diff = self.get(ctx, "q_pred") - self.get(ctx, "q_src")
        return diff.pow(2).sum(-1).mean()
