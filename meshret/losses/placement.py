"""Losses that hold what a viewer sees: kept hand contacts, hand placement, smooth corrections.

They train a network to do in one pass what test-time refinement does (:mod:`meshret.refine`): the
penetration term (:mod:`meshret.losses.penetration`) pushes the arms out of the body, these keep the
motion's meaning while it does.

* ``contact``: the appendix-B contact error made a loss. Hand-sensor/body-sensor pairs closer than
  ``reach`` arm radii in the source must not move apart on the target, each side's distance over its
  own arm radius: ``mean(huber(relu(d̂/r_B − d/r_A)))`` over the source's contact pairs (squared up to
  one arm radius, linear beyond).
* ``hand_placement``: ``1 − cos`` between the source's and the target's hand-to-head, hand-to-chest and
  hand-to-other-hand directions (the posture check of the benchmarks).
* ``ground_truth``: where the batch has a paired ground truth (procedural pairs: the action solved on
  the target's own mesh), the squared distance of the joints to it over height, as the MSE metric.
* ``smooth``: the squared second difference over time of the correction ``Q̂_B − Q_A`` (6D), so the
  correction adds no jitter to the source's own motion.

ctx keys are listed per loss.
"""

from __future__ import annotations

import torch

from ..registry import LOSSES
from ..skeleton import JOINT_INDEX
from .base import Loss

@LOSSES.register("contact")
class ContactKeepLoss(Loss):
    """Source hand contacts kept on the target (appendix B's contact error as a loss).

    ctx keys: ``posed_src``, ``posed_pred`` (B, T, S, 4, 3), ``src``, ``tgt`` (``sensor_valid`` (B, S),
    ``arm_radius`` (B,)), ``contact_groups`` (the layout's hand and body sensor indices, as the metric's:
    :func:`meshret.sensors.layouts.contact_sensor_groups`).

    Args:
        reach: a pair is a contact when the source distance is below ``reach`` arm radii (2: the arm's
            diameter, as the metric).
        skip_paired: leave out the items that have a target motion on another character (ctx ``batch``:
            ``has_gt``, ``src``, ``tgt``): a procedural ground truth or a teacher's pair already says where
            the hands go, while a noisy source's own contact distances would ask them to sink.
        min_distance: the target distance a contact asks for is at least this many arm radii (0: the
            source's own). A source hand sunk into its body has hand-to-body sensor distances near 0, and
            asking the target's for the same pulls its hand into the body the push-out term pushes it out
            of; the output stage keeps placed hands ``contact_margin`` (0.5) arm radii off the body alike.
    """

    keys = ("posed_src", "posed_pred", "src", "tgt", "contact_groups")

    def __init__(self, weight: float = 1.0, reach: float = 2.0, skip_paired: bool = False, min_distance: float = 0.0):
        super().__init__(weight)
        self.reach = float(reach)
        self.skip_paired = bool(skip_paired)
        self.min_distance = float(min_distance)
        if self.skip_paired:
            self.keys = (*self.keys, "batch")

    def forward(self, ctx):
        hand, body = self.get(ctx, "contact_groups")
        ps, pt = self.get(ctx, "posed_src"), self.get(ctx, "posed_pred")
        src, tgt = self.get(ctx, "src"), self.get(ctx, "tgt")
        rs, rt = src["arm_radius"].reshape(-1, 1, 1, 1), tgt["arm_radius"].reshape(-1, 1, 1, 1)
        d_src = torch.cdist(ps[:, :, hand, 0], ps[:, :, body, 0]) / rs  # (B, T, H, Bd)
        d_tgt = torch.cdist(pt[:, :, hand, 0], pt[:, :, body, 0]) / rt
        ok = (src["sensor_valid"][:, hand, None] & src["sensor_valid"][:, None, body]
              & tgt["sensor_valid"][:, hand, None] & tgt["sensor_valid"][:, None, body])[:, None]
        contact = (d_src < self.reach) & ok
        if self.skip_paired:
            batch = self.get(ctx, "batch")
            paired = batch["has_gt"].bool() & (batch["src"] != batch["tgt"])
            contact = contact & ~paired.to(contact.device).reshape(-1, 1, 1, 1)
        gap = torch.relu(d_tgt - d_src.detach().clamp(min=self.min_distance))
        # squared up to one arm radius, linear beyond (Huber): a pair Copy leaves metres away must not
        # outweigh the push-out and placement terms
        gap = torch.where(gap < 1.0, gap.pow(2), 2.0 * gap - 1.0)
        return (gap * contact).sum() / contact.sum().clamp(min=1)


def placement_vectors(joints: torch.Tensor) -> torch.Tensor:
    """(B, T, 22, 3) joint positions -> (B, T, 6, 3): each hand to the head, the chest and the other hand."""
    j = JOINT_INDEX
    out = []
    for hand, other in (("LeftHand", "RightHand"), ("RightHand", "LeftHand")):
        h = joints[:, :, j[hand]]
        out += [joints[:, :, j["Head"]] - h, joints[:, :, j["Spine2"]] - h, joints[:, :, j[other]] - h]
    return torch.stack(out, dim=2)


def placement_cosine(joints_a: torch.Tensor, joints_b: torch.Tensor, eps: float = 1e-3) -> torch.Tensor:
    """(B, T, 22, 3) twice -> (B, T, 6) cosines between the two poses' hand placement directions."""
    va, vb = placement_vectors(joints_a), placement_vectors(joints_b)
    return (va * vb).sum(-1) / (va.norm(dim=-1).clamp(min=eps) * vb.norm(dim=-1).clamp(min=eps))


@LOSSES.register("hand_placement")
class HandPlacementLoss(Loss):
    """``mean(1 − cos)`` of the hand-to-head, hand-to-chest and hand-to-other-hand directions.

    ctx keys: ``joints_src``, ``joints_pred`` (B, T, 22, 3) global joint positions, cm.
    """

    keys = ("joints_src", "joints_pred")

    def forward(self, ctx):
        return (1.0 - placement_cosine(self.get(ctx, "joints_src"), self.get(ctx, "joints_pred"))).mean()


@LOSSES.register("smooth")
class CorrectionSmoothnessLoss(Loss):
    """Mean squared second difference over frames of ``Q̂_B − Q_A`` (6D, summed over the 6 entries).

    ctx keys: ``q_pred``, ``q_src`` (B, T, 22, 6). Zero for windows shorter than 3 frames.
    """

    keys = ("q_pred", "q_src")

    def forward(self, ctx):
        delta = self.get(ctx, "q_pred") - self.get(ctx, "q_src")
        if delta.shape[1] < 3:
            return delta.sum() * 0.0
        acc = delta[:, 2:] - 2 * delta[:, 1:-1] + delta[:, :-2]
        return acc.pow(2).sum(-1).mean()


@LOSSES.register("ground_truth")
class GroundTruthJointLoss(Loss):
    """``mean ||p̂ − p_gt||² / h`` over the joints and frames of the items with a ground truth
    on another character (on the performer itself it is Copy, which ``rec`` already holds).

    ctx keys: ``joints_pred`` (B, T, 22, 3) cm, ``tgt`` (``offsets`` (B, 22, 3), ``height`` (B,)), ``batch``
    (``q_gt`` (B, T, 22, 6), ``root_gt`` (B, T, 3), ``has_gt`` (B,) bool). Zero when no item has one.
    """

    keys = ("joints_pred", "tgt", "batch")

    def forward(self, ctx):
        from ..kinematics import forward_kinematics
        from ..rotations import rotation_6d_to_matrix
        from ..skeleton import CANONICAL_PARENTS

        batch, tgt, pred = self.get(ctx, "batch"), self.get(ctx, "tgt"), self.get(ctx, "joints_pred")
        gt = batch["has_gt"].bool() & (batch["src"] != batch["tgt"])  # a same-character item's is Copy itself
        if not gt.any():
            return pred.sum() * 0.0
        _, p_gt = forward_kinematics(rotation_6d_to_matrix(batch["q_gt"][gt]), batch["root_gt"][gt],
                                     tgt["offsets"][gt][:, None], CANONICAL_PARENTS)
        h = tgt["height"][gt].reshape(-1, 1, 1)
        return ((pred[gt] - p_gt).pow(2).sum(-1) / h).mean()
