"""Joint position errors (paper appendix B): MSE and the root-relative MSE^lc, normalised by height.

``MSE = ‖X_gt − X̂‖² / h``: for every joint of every frame the squared Euclidean distance between
the ground-truth and the retargeted global joint position (cm²), divided by the target
character's height ``h`` (cm), averaged over joints and frames. The unit is therefore cm (cm² per
cm of height). ``MSE^lc`` is the same on root-relative positions (the root joint, index 0,
subtracted per frame), so it ignores the root trajectory: a pure root translation gives 0.
(Averaging the squared error over the three coordinates as well, as some codebases do, gives a
third of these values.)
"""

from __future__ import annotations

import torch

from ..registry import METRICS
from .inputs import MetricInputs, PooledMean


def _heights(height, lead: tuple[int, ...]) -> torch.Tensor:
    """Height(s) broadcast over (*B, T, J): a number or a (*B,) tensor."""
    h = torch.as_tensor(height, dtype=torch.float32)
    return h.reshape(h.shape + (1,) * (len(lead) + 2 - h.ndim)) if h.ndim else h


def joint_errors(pred: torch.Tensor, gt: torch.Tensor, height, local: bool = False) -> torch.Tensor:
    """Per-joint, per-frame ``‖X_gt − X̂‖² / h``: (*B, T, J, 3) twice -> (*B, T, J).

    Args:
        pred, gt: joint positions, cm.
        height: target height in cm, a number or (*B,).
        local: subtract the root joint (index 0) first (MSE^lc).
    """
    pred, gt = torch.as_tensor(pred, dtype=torch.float32), torch.as_tensor(gt, dtype=torch.float32)
    if pred.shape != gt.shape:
        raise ValueError(f"joint MSE: predicted {tuple(pred.shape)} and ground-truth {tuple(gt.shape)} "
                         "positions differ in shape")
    if local:
        pred = pred - pred[..., :1, :]
        gt = gt - gt[..., :1, :]
    sq = ((gt - pred) ** 2).sum(-1)
    return sq / _heights(height, tuple(sq.shape[:-2])).to(sq.device)


def joint_mse(pred: torch.Tensor, gt: torch.Tensor, height, local: bool = False) -> torch.Tensor:
    """MSE (or MSE^lc with ``local``) averaged over joints and frames (and clips); see the module docstring."""
    return joint_errors(pred, gt, height, local).mean()


@METRICS.register("mse")
class JointMSE(PooledMean):
    """MSE accumulated over clips.

    ``update(pred, gt, height)`` with (*B, T, J, 3) joint positions and the height (a number or
    (*B,)); ``compute()`` is the mean over all joints and frames seen.
    """

    is_differentiable = True
    higher_is_better = False
    full_state_update = False
    needs = ("joints", "joints_gt", "height")
    label, unit = "MSE", "cm (squared joint error over height)"

    def __init__(self, local: bool = False, **kwargs):
        super().__init__(**kwargs)
        self.local = local

    def update(self, pred: torch.Tensor, gt: torch.Tensor, height) -> None:
        self.add_values(joint_errors(torch.as_tensor(pred).detach().cpu(), torch.as_tensor(gt).detach().cpu(),
                                     torch.as_tensor(height).detach().cpu(), self.local))

    def update_inputs(self, x: MetricInputs) -> None:
        keep = slice(None) if x.has_gt is None else torch.as_tensor(x.has_gt, dtype=torch.bool).cpu()
        self.update(x.joints[keep], x.joints_gt[keep], torch.as_tensor(x.height)[keep])


@METRICS.register("mse_lc")
class LocalJointMSE(JointMSE):
    """MSE^lc: :class:`JointMSE` on root-relative joint positions."""

    label, unit = "MSE^lc", "cm (root-relative)"

    def __init__(self, local: bool = True, **kwargs):
        super().__init__(local=local, **kwargs)
