"""End-effector loss L_ef (paper §3.4).

``(1 / (T |X|)) Σ_t Σ_{i ∈ X} ||R(Q_A^t, i) − R(Q̂_B^t, i)||_F``, also averaged over the batch, with
R the global rotation of joint i from a rotation-only chain product (no offsets needed: global
rotations do not depend on bone lengths). X = :data:`meshret.skeleton.END_EFFECTORS` (hands,
feet, head) unless ``end_effectors`` names others. The Frobenius norm is taken with a safe square
root, exactly zero (and with a zero, not NaN, gradient) for identical rotations, which is the
case at initialisation (the network starts as a copy of Q_A).

ctx keys: ``q_src`` (B, T, 22, 6), ``q_pred`` (B, T, 22, 6).
"""

from __future__ import annotations

from typing import Sequence

import torch

from ..registry import LOSSES
from ..rotations import rotation_6d_to_matrix
from ..skeleton import CANONICAL_PARENTS, END_EFFECTORS, JOINT_INDEX
from .base import Loss


def safe_norm(x: torch.Tensor, dims) -> torch.Tensor:
    """sqrt of the sum of squares over ``dims``; 0 with a 0 gradient where all entries are 0."""
    sq = x.pow(2).sum(dim=dims)
    nz = sq > 0
    return torch.where(nz, torch.sqrt(torch.where(nz, sq, torch.ones_like(sq))), torch.zeros_like(sq))


def global_rotations(q6: torch.Tensor, joints: Sequence[int], parents=CANONICAL_PARENTS) -> torch.Tensor:
    """(..., N, 6) local rotations -> (..., len(joints), 3, 3) global rotations of ``joints``."""
    R = rotation_6d_to_matrix(q6)
    cache: dict[int, torch.Tensor] = {}

    def glob(j: int) -> torch.Tensor:
        if j not in cache:
            p = parents[j]
            cache[j] = R[..., j, :, :] if p < 0 else glob(p) @ R[..., j, :, :]
        return cache[j]

    return torch.stack([glob(j) for j in joints], dim=-3)


@LOSSES.register("ef")
class EndEffectorLoss(Loss):
    keys = ("q_src", "q_pred")

    def __init__(self, weight: float = 1.0, end_effectors: Sequence[str] = END_EFFECTORS):
        super().__init__(weight)
        self.joints = [JOINT_INDEX[n] for n in end_effectors]

    def forward(self, ctx):
        ra = global_rotations(self.get(ctx, "q_src"), self.joints)
        rb = global_rotations(self.get(ctx, "q_pred"), self.joints)
        return safe_norm(ra - rb, dims=(-2, -1)).mean()
