"""``dense_arms``: the paper's sensor grid with more samples along the arm bones.

Every bone gets ``ls`` × ``phis`` sensors as in :class:`meshret.sensors.layouts.GridLayout`, except the
bones of the arm parts (``left_arm``, ``right_arm``: upper arm, forearm and hand), which get ``arm_ls``
× ``phis``: by default 8 evenly spaced ``l`` (0, 1/8, ..., 7/8) instead of 4. With the defaults that is
12 × 4 × 4 + 6 × 8 × 4 = 384 sensors. Sensor order stays bone-major, then ``l``, then ``φ``.

Fields, encoders and losses work with any sensor count, so a recipe only needs
``layout: {type: dense_arms}`` (or ``layout.type=dense_arms`` on the command line).
"""

from __future__ import annotations

from typing import Sequence

import torch

from meshret.registry import SENSOR_LAYOUTS
from meshret.sensors.layouts import PAPER_LS, PAPER_PHIS, GridLayout

ARM_PARTS = ("left_arm", "right_arm")


class DenseArmsLayout(GridLayout):
    """A grid layout whose arm bones have their own, denser ``l`` samples.

    Args:
        arm_ls: ``l`` values on the arm bones, or a count ``n`` for ``k / n``, ``k = 0..n-1``.
        ls: ``l`` values on the other bones (the paper's four by default).
        phis, n_phi: ray angles, as for :class:`~meshret.sensors.layouts.GridLayout`.
        bones: the bone table (default: all 18 bones).
        arm_parts: body parts whose bones count as arm bones.
        name: layout name (cache key prefix).
    """

    def __init__(self, arm_ls: int | Sequence[float] = 8, ls: Sequence[float] = PAPER_LS,
                 phis: Sequence[float] = PAPER_PHIS, n_phi: int | None = None, bones=None,
                 arm_parts: Sequence[str] = ARM_PARTS, name: str = "dense_arms"):
        super().__init__(bones=bones, ls=ls, phis=phis, n_phi=n_phi, name=name)
        if isinstance(arm_ls, int):
            if arm_ls < 1:
                raise ValueError(f"{name}: arm_ls = {arm_ls}; expected a count >= 1 or a list of l values")
            arm_ls = [k / arm_ls for k in range(arm_ls)]
        self.arm_ls = tuple(float(x) for x in arm_ls)
        for l in self.arm_ls:
            if not 0.0 <= l <= 1.0:
                raise ValueError(f"{name}: arm l = {l} is outside [0, 1]")
        self.arm_parts = tuple(arm_parts)
        rows = []
        for b, bone in enumerate(self.bones):
            bone_ls = self.arm_ls if bone.part in self.arm_parts else self.ls
            rows += [(b, l, p) for l in bone_ls for p in self.phis]
        self._coords = torch.tensor(rows, dtype=torch.float32).reshape(-1, 3)


@SENSOR_LAYOUTS.register("dense_arms")
def dense_arms(arm_ls: int | Sequence[float] = 8, ls: Sequence[float] = PAPER_LS,
               phis: Sequence[float] = PAPER_PHIS, n_phi: int | None = None) -> DenseArmsLayout:
    """The paper's grid with ``arm_ls`` (8) ``l`` samples on the arm bones: 384 sensors by default."""
    return DenseArmsLayout(arm_ls=arm_ls, ls=ls, phis=phis, n_phi=n_phi)
