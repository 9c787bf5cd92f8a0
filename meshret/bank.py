"""The :class:`CharacterBank`: every character of a dataset stacked as tensors the network reads.

Sensors are extracted once per character (cached by mesh content, see :mod:`meshret.sensors.scs`);
batches then carry character indices and the task looks the geometry up here, so no mesh data goes
through the data loaders.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .skeleton import JOINT_INDEX


def hip_heights(rest_joints: torch.Tensor) -> torch.Tensor:
    """(C,) rest hip heights in cm (hips above the lowest foot joint) of (C, 22, 3) rest joints."""
    feet = [JOINT_INDEX[n] for n in ("LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase")]
    return (rest_joints[:, 0, 1] - rest_joints[:, feet, 1].min(dim=1).values).clamp(min=1.0)


@dataclass
class CharacterBank:
    """Stacked per-character tensors (C characters, S sensors).

    Attributes:
        names: C names; sensors (C, S, 4, 3) rest sensors; sensor_valid (C, S) bool; sensor_weights
        (C, S, 22); coords (S, 3); parts (S,); offsets (C, 22, 3) cm; rest_joints (C, 22, 3);
        height (C,) cm; hip_height (C,) cm (rest hips above the lowest foot joint); arm_radius (C,) cm.
    """

    names: list[str]
    sensors: torch.Tensor
    sensor_valid: torch.Tensor
    sensor_weights: torch.Tensor
    coords: torch.Tensor
    parts: torch.Tensor
    offsets: torch.Tensor
    rest_joints: torch.Tensor
    height: torch.Tensor
    hip_height: torch.Tensor
    arm_radius: torch.Tensor

    @classmethod
    def from_characters(cls, characters, layout="paper") -> "CharacterBank":
        from .sensors import extract_sensors

        chars = list(characters)
        sets = [extract_sensors(c, layout) for c in chars]
        rest = torch.stack([c.rest_joints for c in chars])
        return cls(
            names=[c.name for c in chars],
            sensors=torch.stack([s.as_tensor() for s in sets]),
            sensor_valid=torch.stack([s.valid for s in sets]),
            sensor_weights=torch.stack([s.weights for s in sets]),
            coords=sets[0].coords.clone(),
            parts=sets[0].part.clone(),
            offsets=torch.stack([c.skeleton.offsets for c in chars]),
            rest_joints=rest,
            height=torch.tensor([c.height for c in chars], dtype=torch.float32),
            hip_height=hip_heights(rest),
            arm_radius=torch.tensor([c.arm_radius for c in chars], dtype=torch.float32),
        )

    def index(self, name: str) -> int:
        return self.names.index(name)

    def select(self, idx: torch.Tensor) -> dict:
        """Per-batch geometry for character indices (B,)."""
        idx = idx.long().cpu()
        return {"sensors": self.sensors[idx], "sensor_valid": self.sensor_valid[idx],
                "sensor_weights": self.sensor_weights[idx], "offsets": self.offsets[idx],
                "rest_joints": self.rest_joints[idx], "height": self.height[idx], "hip_height": self.hip_height[idx],
                "arm_radius": self.arm_radius[idx]}
