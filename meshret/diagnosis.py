"""Source diagnosis: how much a clip's arms sink into its own performer's body.

Per frame: the share of arm vertices (hands included) inside the rest of the body (the winding-number
test of :mod:`meshret.metrics.penetration`), their depth, and which arm/hand *sensors* are inside (a
sensor takes the state of its nearest arm vertex at rest). A clip is flagged as *penetrating* when
its mean per-frame ratio exceeds ``flag_ratio`` (default 2 %) — such a source's DMI field records
"hand behind the torso surface", which the clean-target field option (:mod:`meshret.fields.clean`)
turns back into contact.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .metrics.penetration import motion_penetration
from .skeleton import ARM_PARTS

FLAG_RATIO = 0.02


@dataclass
class SourceDiagnosis:
    """Per-frame penetration of a clip on its own character.

    Attributes:
        frames: (F,) indices of the evaluated frames.
        ratio: (F,) share of arm vertices inside the rest of the body.
        max_depth: (F,) deepest penetrating arm vertex, cm (0 when none).
        sensor_inside: (F, S) bool, arm sensors inside (False for non-arm sensors).
        sensor_depth: (F, S) depth of those sensors, cm.
        fps: the clip's frame rate.
    """

    frames: torch.Tensor
    ratio: torch.Tensor
    max_depth: torch.Tensor
    sensor_inside: torch.Tensor
    sensor_depth: torch.Tensor
    fps: float
    flag_ratio: float = FLAG_RATIO

    @property
    def penetrating(self) -> bool:
        return float(self.ratio.mean()) > self.flag_ratio

    def summary(self) -> dict:
        r = self.ratio
        return {
            "frames_evaluated": int(len(self.frames)),
            "mean_ratio": float(r.mean()), "max_ratio": float(r.max()),
            "frames_over_1pct": float((r > 0.01).float().mean()),
            "max_depth_cm": float(self.max_depth.max()),
            "mean_sensors_inside": float(self.sensor_inside.sum(1).float().mean()),
            "penetrating": self.penetrating,
        }

    def to_dict(self) -> dict:
        return {"summary": self.summary(), "fps": self.fps, "frames": self.frames.tolist(),
                "ratio": [round(float(x), 5) for x in self.ratio],
                "max_depth_cm": [round(float(x), 3) for x in self.max_depth],
                "sensors_inside": self.sensor_inside.sum(1).tolist()}


def diagnose(character, motion, *, step: int = 1, layout="paper") -> SourceDiagnosis:
    """Diagnose ``motion`` on ``character`` (its performer), every ``step``-th frame."""
    from .sensors import extract_sensors

    frames, res = motion_penetration(character, motion, step, with_depth=True)
    mask, depth = res.mask, res.depth
    arm_v = torch.isin(character.parts, torch.tensor(ARM_PARTS))
    sensors = extract_sensors(character, layout)
    arm_s = torch.isin(sensors.part, torch.tensor(ARM_PARTS)) & sensors.valid
    arm_idx = arm_v.nonzero()[:, 0]
    S = sensors.points.shape[0]
    inside = torch.zeros(len(frames), S, dtype=torch.bool)
    sdepth = torch.zeros(len(frames), S)
    if arm_s.any() and len(arm_idx):
        nearest = arm_idx[torch.cdist(sensors.points[arm_s], character.vertices[arm_idx]).argmin(1)]
        inside[:, arm_s] = mask[:, nearest]
        sdepth[:, arm_s] = depth[:, nearest].clamp(min=0) * mask[:, nearest]
    max_depth = (depth * mask).amax(1).clamp(min=0) if mask.numel() else torch.zeros(len(frames))
    return SourceDiagnosis(frames, res.ratio, max_depth, inside, sdepth, float(motion.fps))
