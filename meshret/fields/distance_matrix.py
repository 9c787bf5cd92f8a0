"""The distance-matrix ablation field (``dm``): same pairs as DMI, the pair distance over the height.

Feature columns (P = 7): ``dist`` (``‖p_j − p_i‖ / height``), then ``b_i, b_j, l_i, l_j, phi_i, phi_j``.
Registered as ``distance_matrix`` in :data:`meshret.registry.FIELDS`.
"""

from __future__ import annotations

import torch

from ..errors import InvalidValueError
from ..registry import FIELDS
from .base import PairField


@FIELDS.register("distance_matrix")
class DistanceMatrixField(PairField):
    """Height-normalised pair distances (pass ``height`` (B,) to :meth:`compute` / ``__call__``).

    Args: as :class:`~meshret.fields.dmi.DMIField` (``L``, ``proximal_ratio``, ``groups``, ``layout``).
    """

    columns_geometry = ("dist",)

    def __init__(self, L: int = 20, proximal_ratio: float = 0.5, groups=None, clean: bool = False, layout="paper"):
        super().__init__(L, proximal_ratio, groups, layout)
        self.clean = bool(clean)

    def geometry(self, p_i, frames_i, p_j, height=None):
        if height is None:
            raise InvalidValueError("distance_matrix field: pass height (B,) in cm to compute() / the call")
        h = torch.as_tensor(height, dtype=p_j.dtype, device=p_j.device).reshape(-1)
        if h.numel() == 1:
            h = h.expand(p_j.shape[0])
        if h.shape[0] != p_j.shape[0] or not bool((h > 0).all()):
            raise InvalidValueError(f"distance_matrix field: height must be (B,) = ({p_j.shape[0]},) positive "
                                    f"values, got {tuple(h.shape)}")
        delta = p_j - p_i[:, :, :, None, :]
        dist = torch.sqrt((delta * delta).sum(-1, keepdim=True) + 1e-12)  # finite gradient at zero distance
        return dist / h.reshape(-1, 1, 1, 1, 1)
