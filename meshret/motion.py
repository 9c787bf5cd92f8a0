"""The :class:`Motion` record: root translation and local joint rotations on the canonical skeleton."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from .errors import InvalidValueError
from .rotations import matrix_to_6d, matrix_to_quaternion, quaternion_to_matrix, rotation_6d_to_matrix, slerp_quaternions
from .skeleton import CANONICAL_JOINTS


@dataclass
class Motion:
    """A motion clip.

    Attributes:
        root: (T, 3) float32 world position of the root joint (hips) per frame, cm, Y up.
        rotations: (T, N, 6) float32 local joint rotations in the 6D representation (first two columns
            of the rotation matrix, see :mod:`meshret.rotations`), in the world-aligned rest frame of the
            skeleton (identity = rest pose).
        fps: frames per second.
        joint_names: the N joint names (canonical by default).
        name: clip name, for logs and outputs.
        source: where the clip came from (file path), for messages.
    """

    root: torch.Tensor
    rotations: torch.Tensor
    fps: float = 30.0
    joint_names: list[str] = field(default_factory=lambda: list(CANONICAL_JOINTS))
    name: str = "motion"
    source: str = ""

    def __post_init__(self) -> None:
        self.root = torch.as_tensor(self.root, dtype=torch.float32)
        self.rotations = torch.as_tensor(self.rotations, dtype=torch.float32)
        if self.rotations.shape[-2:] == (3, 3):
            self.rotations = matrix_to_6d(self.rotations)
        where = self.source or self.name
        if self.rotations.ndim != 3 or self.rotations.shape[-1] != 6:
            raise InvalidValueError(f"{where}: rotations must be (T, N, 6) or (T, N, 3, 3), got {tuple(self.rotations.shape)}")
        if self.root.shape != (self.rotations.shape[0], 3):
            raise InvalidValueError(f"{where}: root must be (T, 3) = ({self.rotations.shape[0]}, 3), got {tuple(self.root.shape)}")
        if self.rotations.shape[1] != len(self.joint_names):
            raise InvalidValueError(f"{where}: {self.rotations.shape[1]} joints in rotations, {len(self.joint_names)} names")
        for label, t in (("rotations", self.rotations), ("root translation", self.root)):
            bad = ~torch.isfinite(t)
            if bad.any():
                frame = int(bad.reshape(t.shape[0], -1).any(-1).nonzero()[0])
                raise InvalidValueError(f"{where}: {label} hold NaN or infinite values (first at frame {frame})")
        if not self.fps > 0:
            raise InvalidValueError(f"{where}: fps must be positive, got {self.fps}")

    @property
    def num_frames(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to one frame past the last."""
        return self.num_frames / self.fps

    def matrices(self) -> torch.Tensor:
        """(T, N, 3, 3) local rotation matrices."""
        return rotation_6d_to_matrix(self.rotations)

    def quaternions(self) -> torch.Tensor:
        """(T, N, 4) local rotations as unit quaternions (x, y, z, w)."""
        return matrix_to_quaternion(self.matrices())

    def resample(self, fps: float = 30.0, num_frames: int | None = None) -> "Motion":
        """The clip at another frame rate (linear root, slerp rotations), same duration.

        ``num_frames`` fixes the output length (for example the length of the clip a 30 fps copy was made
        from, so a round trip keeps the frame count); by default it follows from the duration.
        """
        if abs(fps - self.fps) < 1e-6 and num_frames in (None, self.num_frames):
            return self
        n_out = num_frames or max(1, int(round((self.num_frames - 1) * fps / self.fps)) + 1)
        times = torch.arange(n_out, dtype=torch.float64) * (self.fps / fps)
        times = times.clamp(max=self.num_frames - 1)
        i0 = times.floor().long().clamp(max=self.num_frames - 1)
        i1 = (i0 + 1).clamp(max=self.num_frames - 1)
        t = (times - i0).float()
        root = self.root[i0] * (1 - t[:, None]) + self.root[i1] * t[:, None]
        if bool((t == 0).all()):  # every output frame is an input frame (60 -> 30 fps): no interpolation
            return Motion(root, self.rotations[i0], fps, list(self.joint_names), self.name, self.source)
        Q = self.quaternions()  # once per frame, then indexed (not once per output frame and end)
        rot = quaternion_to_matrix(slerp_quaternions(Q[i0], Q[i1], t[:, None].expand(-1, Q.shape[1])))
        return Motion(root, rot, fps, list(self.joint_names), self.name, self.source)

    def slice(self, start: int, stop: int) -> "Motion":
        return Motion(self.root[start:stop], self.rotations[start:stop], self.fps, list(self.joint_names), self.name,
                      self.source)

    def to_dict(self) -> dict:
        return {"root": self.root, "rotations": self.rotations, "fps": float(self.fps),
                "joint_names": list(self.joint_names), "name": self.name}

    @classmethod
    def from_dict(cls, d: dict) -> "Motion":
        return cls(d["root"], d["rotations"], d["fps"], list(d["joint_names"]), d.get("name", "motion"))
