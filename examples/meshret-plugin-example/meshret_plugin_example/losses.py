"""``hand_speed``: keep the hands moving as fast as the source's (in body heights per second).

For the source motion ``Q_A`` on the source skeleton and the retargeted ``Q̂_B`` on the target
skeleton, the hand joints are posed by forward kinematics with the root at the origin (so the speeds
are relative to the hips: root translation is the retargeter's separate output), divided by each
character's height, and differenced over frames. The loss is the mean squared difference of the two
speeds, in heights per second (``fps`` frames a second), over the batch, the frames and the hands.

ctx keys (see :mod:`meshret.losses`): ``q_src`` and ``q_pred`` (B, T, 22, 6) local 6D rotations,
``src`` and ``tgt`` (the characters' geometry: ``offsets`` (B, 22, 3) cm, ``height`` (B,) cm).
"""

from __future__ import annotations

from typing import Sequence

import torch

from meshret.kinematics import forward_kinematics
from meshret.losses import Loss, safe_norm
from meshret.registry import LOSSES
from meshret.rotations import rotation_6d_to_matrix
from meshret.skeleton import CANONICAL_PARENTS, JOINT_INDEX


def hand_speeds(q6: torch.Tensor, offsets: torch.Tensor, height: torch.Tensor, joints: Sequence[int],
                fps: float = 30.0) -> torch.Tensor:
    """(B, T, 22, 6) rotations -> (B, T-1, len(joints)) root-relative speeds in heights per second."""
    R = rotation_6d_to_matrix(q6)
    root = torch.zeros(R.shape[:-3] + (3,), dtype=R.dtype, device=R.device)
    _, pos = forward_kinematics(R, root, offsets[:, None].to(R.dtype), CANONICAL_PARENTS)
    p = pos[..., list(joints), :] / height.to(R.dtype)[:, None, None, None]
    return safe_norm(p[:, 1:] - p[:, :-1], dims=-1) * fps


@LOSSES.register("hand_speed")
class HandSpeedLoss(Loss):
    """Mean squared difference of the hand speeds of ``q_pred`` (target body) and ``q_src`` (source body).

    Args:
        weight: the loss weight in the recipe's weighted sum.
        joints: the joints whose speeds are compared (default both hands).
        fps: frames per second of the windows (speeds are per second).
    """

    keys = ("q_src", "q_pred", "src", "tgt")

    def __init__(self, weight: float = 1.0, joints: Sequence[str] = ("LeftHand", "RightHand"), fps: float = 30.0):
        super().__init__(weight)
        self.joints = [JOINT_INDEX[j] for j in joints]
        self.fps = float(fps)

    def forward(self, ctx):
        src, tgt = self.get(ctx, "src"), self.get(ctx, "tgt")
        v_src = hand_speeds(self.get(ctx, "q_src"), src["offsets"], src["height"], self.joints, self.fps)
        v_pred = hand_speeds(self.get(ctx, "q_pred"), tgt["offsets"], tgt["height"], self.joints, self.fps)
        if v_src.shape[1] == 0:  # single-frame windows have no speed
            return v_pred.sum() * 0.0
        return (v_pred - v_src).pow(2).mean()
