"""Motion encoder: per-frame MLP over the source rotations and root (paper §3.4: "an MLP").

Per-frame input (136 numbers): the 22 × 6 local rotations, the root velocity
``root_t - root_{t-1}`` (zero at t = 0) and the root height ``root_t[y]`` (Y up), both divided by
the source character's height. The absolute horizontal root position is left out: retargeting does
not depend on where on the floor the clip takes place.
"""

from __future__ import annotations

import torch
from torch import nn

from ..registry import ENCODERS
from ..skeleton import NUM_JOINTS


def root_features(root: torch.Tensor, height: torch.Tensor) -> torch.Tensor:
    """(B, T, 3) root in cm, (B,) height -> (B, T, 4): [velocity / h (3), root height / h (1)]."""
    h = height.to(root.dtype).reshape(-1, 1, 1)
    vel = torch.diff(root, dim=1, prepend=root[:, :1])
    return torch.cat([vel, root[..., 1:2]], dim=-1) / h


@ENCODERS.register("motion_mlp")
class MotionEncoder(nn.Module):
    """MLP ``Linear -> LayerNorm -> ReLU`` × (layers - 1), then ``Linear`` to d_model, per frame.

    Shapes:
        forward(q (B, T, 22, 6), root (B, T, 3) cm, height (B,)) -> (B, T, d_model)
    """

    def __init__(self, d_model: int = 256, layers: int = 3, hidden: int | None = None, joints: int = NUM_JOINTS):
        super().__init__()
        hidden = hidden or d_model
        self.joints = joints
        dims = [joints * 6 + 4] + [hidden] * (layers - 1) + [d_model]
        mods: list[nn.Module] = []
        for i in range(layers):
            mods.append(nn.Linear(dims[i], dims[i + 1]))
            if i < layers - 1:
                mods += [nn.LayerNorm(dims[i + 1]), nn.ReLU(inplace=True)]
        self.mlp = nn.Sequential(*mods)

    def forward(self, q: torch.Tensor, root: torch.Tensor, height: torch.Tensor) -> torch.Tensor:
        B, T = q.shape[:2]
        x = torch.cat([q.reshape(B, T, -1), root_features(root, height)], dim=-1)
        return self.mlp(x)
