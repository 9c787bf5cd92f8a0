"""Per-character and per-clip data of the evaluation metrics: metric-layout sensors, posed clips."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import ConfigError
from ..motion import Motion
from ..rotations import rotation_6d_to_matrix
from ..skeleton import CANONICAL_PARENTS


@dataclass
class _CharacterGeometry:
    sensors: torch.Tensor  # (S, 4, 3) rest sensors of the metrics layout
    sensor_weights: torch.Tensor  # (S, 22)
    sensor_valid: torch.Tensor  # (S,)
    body_split: object  # meshret.metrics.penetration.BodySplit


class MetricGeometry:
    """Per-character data the metrics need (metric-layout sensors, the arm/body split), built once.

    The Contact Error's sensor groups are the layout's own (:meth:`SensorLayout.contact_groups`: the
    hand bones by name, against every non-arm sensor).
    """

    def __init__(self, layout="paper"):
        from ..sensors import as_layout

        self.layout = as_layout(layout)
        self.hand_sensors, self.body_sensors = self.layout.contact_groups()
        if not len(self.hand_sensors) or not len(self.body_sensors):
            raise ConfigError(f"metrics layout {self.layout!r}: contact error needs sensors on the hands "
                              "(bones LeftHand/RightHand) and on non-arm parts")
        self._cache: dict[str, _CharacterGeometry] = {}

    def __call__(self, character) -> _CharacterGeometry:
        key = character.digest()
        if key not in self._cache:
            from ..metrics.penetration import split_body
            from ..sensors import extract_sensors

            s = extract_sensors(character, self.layout)
            self._cache[key] = _CharacterGeometry(s.as_tensor(), s.weights, s.valid,
                                                  split_body(character.faces, character.parts, character.vertices))
        return self._cache[key]


@dataclass
class Posed:
    """A clip on a character, with what every metric needs (penetration measured once)."""

    character: object
    joints: torch.Tensor  # (T, 22, 3)
    global_rotations: torch.Tensor  # (T, 22, 3, 3)
    sensors: torch.Tensor  # (T, S, 3) sensor points
    valid: torch.Tensor  # (S,)
    penetration: torch.Tensor  # (T',) per-frame ratios on the sampled frames
    fps: float


def pose(character, motion: Motion, geometry: MetricGeometry, penetration_stride: int) -> Posed:
    """``motion`` posed on ``character``: joints, metric-layout sensors, penetration on every
    ``penetration_stride``-th frame."""
    from ..kinematics import forward_kinematics
    from ..metrics import penetration, pose_vertices
    from ..sensors import pose_sensors

    g = geometry(character)
    R = rotation_6d_to_matrix(motion.rotations)
    root = motion.root
    sk = character.skeleton
    with torch.no_grad():
        global_rotations, joints = forward_kinematics(R, torch.as_tensor(root, dtype=torch.float32), sk.offsets,
                                                      sk.parents)
        sensors = pose_sensors(g.sensors, g.sensor_weights, R[None], root[None], character.skeleton.offsets,
                               CANONICAL_PARENTS)[0, :, :, 0]
        sub = slice(None, None, max(1, int(penetration_stride)))
        verts = pose_vertices(character, R[sub], root[sub])
        ratio = penetration(verts, character.faces, character.parts, split=g.body_split).ratio
    return Posed(character, joints, global_rotations, sensors, g.sensor_valid, ratio, float(motion.fps))
