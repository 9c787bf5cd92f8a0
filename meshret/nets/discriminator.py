"""Motion discriminator δ(Q) for the adversarial loss (the paper leaves its design open).

A stack of 1-D temporal convolutions over the per-frame 22 × 6 local rotations (no root, no
character information), LeakyReLU 0.2 between layers, a mean over time, and a Linear to one logit
per window.

The rotations are first projected onto valid rotations (6D -> Gram-Schmidt -> 6D, ``project``
on by default): the generator's 6D output is an unconstrained residual, while real data holds
orthonormal columns, and without the projection the discriminator could tell them apart by the
column norms alone rather than by the motion.
"""

from __future__ import annotations

import torch
from torch import nn

from ..registry import DISCRIMINATORS
from ..rotations import matrix_to_6d, rotation_6d_to_matrix
from ..skeleton import NUM_JOINTS


@DISCRIMINATORS.register("temporal_conv")
class TemporalConvDiscriminator(nn.Module):
    """1-D temporal CNN on rotations -> per-window logits.

    Args:
        channels: width of every convolution.
        layers: number of convolutions.
        kernel: temporal kernel size (odd; padding keeps the length).
        spectral_norm: wrap convolutions and the output Linear in spectral normalisation.
        project: project the 6D input onto rotations first (see the module notes).

    Shapes:
        forward(q (B, T, 22, 6)) -> (B,) logits
    """

    def __init__(self, channels: int = 256, layers: int = 3, kernel: int = 5, spectral_norm: bool = False,
                 project: bool = True, joints: int = NUM_JOINTS):
        super().__init__()
        wrap = nn.utils.parametrizations.spectral_norm if spectral_norm else (lambda m: m)
        self.project = project
        mods: list[nn.Module] = []
        prev = joints * 6
        for _ in range(layers):
            mods += [wrap(nn.Conv1d(prev, channels, kernel, padding=kernel // 2)), nn.LeakyReLU(0.2)]
            prev = channels
        self.convs = nn.Sequential(*mods)
        self.out = wrap(nn.Linear(prev, 1))

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        B, T = q.shape[:2]
        if self.project:
            q = matrix_to_6d(rotation_6d_to_matrix(q))
        h = self.convs(q.reshape(B, T, -1).transpose(1, 2))  # (B, C, T)
        return self.out(h.mean(dim=-1))[:, 0]
