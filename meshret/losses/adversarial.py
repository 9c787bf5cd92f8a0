"""Adversarial losses (paper §3.4: δ(·) on rotations, the standard GAN objective).

The generator side is the non-saturating form ``E[-log δ(Q̂_B)] = mean softplus(-logit)``.
ctx keys: ``disc_fake_logits`` (B,), the discriminator's logits for the prediction (with gradients
to the generator). The discriminator step uses :func:`discriminator_loss`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ..registry import LOSSES
from .base import Loss


def discriminator_loss(real_logits: torch.Tensor, fake_logits: torch.Tensor) -> torch.Tensor:
    """BCE with logits: real -> 1, fake -> 0; the sum of the two batch means (= −L_adv of the paper).

    Pass the fake logits of a *detached* prediction.
    """
    real = F.binary_cross_entropy_with_logits(real_logits, torch.ones_like(real_logits))
    fake = F.binary_cross_entropy_with_logits(fake_logits, torch.zeros_like(fake_logits))
    return real + fake


@LOSSES.register("adv")
class AdversarialLoss(Loss):
    keys = ("disc_fake_logits",)

    def forward(self, ctx):
        return F.softplus(-self.get(ctx, "disc_fake_logits")).mean()
