"""Arm samples pushed out of the target's body read from its distance grid, the one the output stage reads.

The sample-frame proxy (:class:`~meshret.losses.penetration.SurfacePenetrationLoss`: the height above the
nearest body sample's tangent plane) disagrees with the body on the characters the bundled network was
measured on: over the first 600 frames of the held-out Angry and Gangnam Style clips on Mousey and
Sporty_Granny, Copy's arm samples on the glTF Mannequin are 2.6–3.3 % inside its body by the distance grid
and 12.0–13.2 % by the proxy, whose penalty there is 9–33× the grid's: upper-arm samples under the shoulder
read the shoulder's top as their nearest tangent plane (on Angry, Mousey → Mannequin, 25 % and 17 % of the
upper arms' samples, whose nearest body sample is on a shoulder for 88 % of them, 3.5 cm outside the body
by the grid on average and 3.6 cm "inside" by the proxy). On Goblin_D_Shareyko the proxy misses 6–8 % of the
samples that are inside (its penalty a third of the grid's). A network trained on the proxy is pushed where nothing
is wrong and not pushed where the arm sinks.

This term reads the target's :class:`~meshret.body_sdf.BodySDF` (the body's signed distance, posed by
rigid pieces; exact wherever skinning is rigid, differentiable by trilinear reads) at the predicted pose's
arm samples: ``mean(relu(margin − s)²) / R²`` over every item's arm samples and frames, ``R`` the target's
arm radius. The body pieces' transforms are detached: the term moves the arms, never the body.

ctx keys: ``posed_samples_pred`` (B, T', P, 4, 3) (the first ``n_arm`` on the arms), ``samples_n_arm``,
``skin_pred`` (``A_R`` (B, T', 22, 3, 3), ``A_t`` (B, T', 22, 3): the skinning transforms at the same
frames), ``body_grids`` (a sequence of BodySDF, one per bank character), ``batch`` (``tgt`` (B,) bank
indices), ``tgt`` (``arm_radius`` (B,) cm).
"""

from __future__ import annotations

import torch

from ..registry import LOSSES
from .base import Loss


def grid_penetration_penalty(arm_points, A_R, A_t, grid, radius, margin: float) -> torch.Tensor:
    """(N,) per item ``mean(relu(margin − s)²) / R²`` of one character's grid.

    Args:
        arm_points: (N, T, P, 3) posed arm samples (cm) of N items on the same target; A_R, A_t: (N, T, 22,
            3, 3), (N, T, 22, 3) their skinning transforms (detached here); grid: the target's BodySDF;
        radius: (N,) arm radius (cm); margin: cm kept between arm and body.
    """
    N, T, P, _ = arm_points.shape
    s = grid.query(arm_points.reshape(N * T, P, 3), A_R.detach().reshape(N * T, 22, 3, 3),
                   A_t.detach().reshape(N * T, 22, 3))
    pen = torch.relu(margin - s).pow(2).reshape(N, T * P).mean(-1)
    return pen / radius.pow(2)


@LOSSES.register("grid_penetration")
class GridPenetrationLoss(Loss):
    """Arm surface samples inside the target's body by its distance grid (module docstring).

    Args:
        margin: cm kept between an arm sample and the body (0.5: a hand resting on a hip is fine).
    """

    keys = ("posed_samples_pred", "samples_n_arm", "skin_pred", "body_grids", "batch", "tgt")

    def __init__(self, weight: float = 1.0, margin: float = 0.5):
        super().__init__(weight)
        self.margin = float(margin)

    def forward(self, ctx):
        posed = self.get(ctx, "posed_samples_pred")
        n_arm = int(self.get(ctx, "samples_n_arm"))
        A_R, A_t = self.get(ctx, "skin_pred")
        grids = self.get(ctx, "body_grids")
        targets = self.get(ctx, "batch")["tgt"].long()
        radius = self.get(ctx, "tgt")["arm_radius"].to(posed.dtype)
        arm = posed[:, :, :n_arm, 0]
        per_item = torch.zeros(arm.shape[0], dtype=posed.dtype, device=posed.device)
        for k in torch.unique(targets).tolist():  # one grid per target character in the batch
            sel = (targets == k).nonzero(as_tuple=True)[0]
            per_item = per_item.index_put((sel,), grid_penetration_penalty(arm[sel], A_R[sel], A_t[sel], grids[k],
                                                                           radius[sel], self.margin))
        return per_item.mean()
