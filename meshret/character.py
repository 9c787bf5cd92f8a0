"""The :class:`Character` record: a skinned mesh on the canonical skeleton."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np
import torch

from .errors import InvalidValueError
from .skeleton import JOINT_INDEX, JOINT_PART, PART_INDEX, Skeleton


@dataclass
class Character:
    """A skinned character in its rest (T) pose on the canonical 22-joint skeleton.

    Attributes:
        name: character name.
        vertices: (V, 3) float32 rest mesh vertices, cm, Y up, in the skeleton's frame (the root joint
            sits at ``skeleton.offsets[0]``; feet near y = 0 for Mixamo characters).
        faces: (F, 3) int64 triangles.
        skeleton: the canonical skeleton with its rest offsets.
        weights: (V, 22) float32 skin weights, rows sum to 1.
        parts: (V,) int64 body-part label per vertex, indices into :data:`meshret.skeleton.BODY_PARTS`.
        forward: (3,) unit facing direction (+Z for Mixamo).
        height: standing height in cm (vertex extent along Y).
        arm_radius: mean radius of the forearms in cm.
        rig: the file's own rig (a :class:`meshret.io.rig.SourceRig`) and ``joint_map``, kept so outputs
            can be written on the character's original skeleton; ``None`` for generated characters.
        source: the file it came from.
    """

    name: str
    vertices: torch.Tensor
    faces: torch.Tensor
    skeleton: Skeleton
    weights: torch.Tensor
    parts: torch.Tensor | None = None
    forward: torch.Tensor | None = None
    height: float | None = None
    arm_radius: float | None = None
    rig: object | None = None
    joint_map: object | None = None
    source: str = ""
    _digest: str | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        where = self.source or self.name
        self.vertices = torch.as_tensor(np.asarray(self.vertices), dtype=torch.float32)
        self.faces = torch.as_tensor(np.asarray(self.faces), dtype=torch.int64)
        self.weights = torch.as_tensor(np.asarray(self.weights), dtype=torch.float32)
        V = self.vertices.shape[0]
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise InvalidValueError(f"{where}: vertices must be (V, 3), got {tuple(self.vertices.shape)}")
        if not torch.isfinite(self.vertices).all():
            raise InvalidValueError(f"{where}: vertices hold NaN or infinite values")
        if self.weights.shape != (V, self.skeleton.num_joints):
            raise InvalidValueError(
                f"{where}: skin weights must be (V, N) = ({V}, {self.skeleton.num_joints}), got {tuple(self.weights.shape)}")
        if self.faces.numel() and (self.faces.min() < 0 or self.faces.max() >= V):
            raise InvalidValueError(f"{where}: face indices outside 0..{V - 1}")
        if self.parts is None:
            self.parts = default_parts(self.weights)
        self.parts = torch.as_tensor(np.asarray(self.parts), dtype=torch.int64)
        if self.forward is None:
            self.forward = torch.tensor([0.0, 0.0, 1.0])
        self.forward = torch.nn.functional.normalize(torch.as_tensor(self.forward, dtype=torch.float32), dim=0)
        if self.height is None:
            self.height = float(self.vertices[:, 1].max() - self.vertices[:, 1].min())
        if self.arm_radius is None:
            self.arm_radius = estimate_arm_radius(self.vertices, self.weights, self.skeleton)

    @property
    def num_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def rest_joints(self) -> torch.Tensor:
        """(22, 3) rest joint positions, cm."""
        return self.skeleton.rest_positions

    def digest(self) -> str:
        """Content hash of mesh, weights and skeleton (cache key for derived data such as sensors)."""
        if self._digest is None:
            h = hashlib.sha1()
            for t in (self.vertices, self.faces, self.weights, self.skeleton.offsets, self.forward):
                h.update(t.detach().cpu().numpy().tobytes())
            self._digest = h.hexdigest()[:16]
        return self._digest

    def to_trimesh(self):
        import trimesh

        return trimesh.Trimesh(self.vertices.numpy(), self.faces.numpy(), process=False)

    def to_dict(self) -> dict:
        """Plain containers (tensors, lists, numbers) only, for checkpoints and caches."""
        return {
            "name": self.name, "vertices": self.vertices, "faces": self.faces, "skeleton": self.skeleton.to_dict(),
            "weights": self.weights, "parts": self.parts, "forward": self.forward, "height": float(self.height),
            "arm_radius": float(self.arm_radius),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Character":
        return cls(d["name"], d["vertices"], d["faces"], Skeleton.from_dict(d["skeleton"]), d["weights"], d["parts"],
                   d["forward"], d["height"], d["arm_radius"])


def default_parts(weights: torch.Tensor) -> torch.Tensor:
    """(V,) body-part labels from the dominant joint of each vertex (see :data:`JOINT_PART`)."""
    joint_part = torch.tensor([PART_INDEX[p] for p in JOINT_PART])
    # numpy's argmax: torch's is ~100x slower on this CPU for (V, 22) rows
    return joint_part[torch.from_numpy(weights.detach().cpu().numpy().argmax(axis=1))]


def estimate_arm_radius(vertices: torch.Tensor, weights: torch.Tensor, skeleton: Skeleton) -> float:
    """Mean distance of forearm-dominated vertices to the forearm bone axis, cm.

    Falls back to 4 % of the height when no vertex is dominated by a forearm.
    """
    rest = skeleton.rest_positions
    dominant = torch.from_numpy(weights.detach().cpu().numpy().argmax(axis=1))
    radii = []
    for side in ("Left", "Right"):
        j = JOINT_INDEX[f"{side}ForeArm"]
        c = JOINT_INDEX[f"{side}Hand"]
        mask = dominant == j
        if mask.sum() < 4:
            continue
        a, b = rest[j], rest[c]
        d = torch.nn.functional.normalize(b - a, dim=0)
        rel = vertices[mask] - a
        radial = rel - (rel @ d)[:, None] * d
        radii.append(radial.norm(dim=1).median())
    if not radii:
        return float(0.04 * (vertices[:, 1].max() - vertices[:, 1].min()))
    return float(torch.stack(radii).mean())
