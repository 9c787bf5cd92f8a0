"""The dense mesh interaction field (DMI, paper §3.3).

For every selected pair ``(i, j)`` (see :mod:`meshret.fields.base`) and frame ``t``:
``d^{t,i,j} = t_i⁻¹ (p_j^t − p_i^t)``, the target's position in the observer's tangent frame. The
frames are stored as rows ``[n, t, b]`` (orthonormal), so ``t_i⁻¹ Δ = frames_i @ Δ =
(n·Δ, t·Δ, b·Δ)``: the first component is the height of ``j`` above the observer's tangent plane
(negative: behind the surface, i.e. penetration side), the second its offset along the bone.

Feature columns (P = 9), in order: ``d_n, d_t, d_b`` (cm), ``b_i, b_j`` (bone indices as floats),
``l_i, l_j``, ``phi_i, phi_j`` (radians). Registered as ``dmi`` in :data:`meshret.registry.FIELDS`;
``proximal_ratio`` 1.0 is the paper's ``cls`` ablation (nearest only), 0.0 its ``far`` ablation.
"""

from __future__ import annotations

import torch

from ..registry import FIELDS
from .base import PairField


@FIELDS.register("dmi")
class DMIField(PairField):
    """Observer-frame pair vectors.

    Args:
        L: target sensors per target part (paper: 20).
        proximal_ratio: fraction of the L that are the nearest; the rest are the farthest.
        groups: ``{observer part: [target parts]}`` (default: the paper's four groups).
        clean: turn the source's interpenetrating near pairs into contact pairs before the consistency
            loss (see :mod:`meshret.fields.clean`); off in the paper-faithful ``meshret`` recipe.
        clean_margin: cm above the observer's tangent plane a cleaned pair is put at.
        layout: sensor layout giving the default parts and coordinates (default ``paper``).
    """

    columns_geometry = ("d_n", "d_t", "d_b")

    def __init__(self, L: int = 20, proximal_ratio: float = 0.5, groups=None, clean: bool = False,
                 clean_margin: float = 0.3, layout="paper"):
        super().__init__(L, proximal_ratio, groups, layout)
        self.clean = bool(clean)
        self.clean_margin = float(clean_margin)

    def clean_source(self, field, posed, arm_radius):
        """The source field, cleaned when ``clean`` is on (reach: two arm radii)."""
        if not self.clean:
            return field
        from .clean import clean_field

        return clean_field(field, posed, 2 * arm_radius, self.clean_margin)

    def geometry(self, p_i, frames_i, p_j, height=None):
        """(B, T, K, 3), (B, T, K, 3, 3), (B, T, K, M, 3) -> (B, T, K, M, 3) d in cm."""
        delta = p_j - p_i[:, :, :, None, :]
        return torch.einsum("btkrc,btkmc->btkmr", frames_i, delta)
