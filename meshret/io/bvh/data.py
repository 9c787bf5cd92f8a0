"""The contents of a BVH file as written: :class:`BvhData`, channel names and the frame rate rule."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Channel names, canonical spelling (the parser accepts any letter case).
CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CHANNEL_LOOKUP = {c.lower(): c for c in CHANNEL_NAMES}


@dataclass
class BvhData:
    """The contents of a BVH file, as written.

    Attributes:
        names: joint names (J), in file order (parents first).
        parents: parent index per joint, -1 for roots.
        offsets: (J, 3) float64 ``OFFSET`` of every joint.
        channels: per joint, its channel names in file order (canonical spelling, e.g. ``Zrotation``).
        end_sites: joint index -> (3,) ``OFFSET`` of its ``End Site``.
        frames: (T, C) float64 channel values, C = total channel count.
        frame_time: seconds per frame.
        path: the file the data came from (for messages), ``""`` when unknown.
    """

    names: list[str]
    parents: list[int]
    offsets: np.ndarray
    channels: list[list[str]]
    end_sites: dict[int, np.ndarray]
    frames: np.ndarray
    frame_time: float
    path: str = ""
    _starts: list[int] | None = field(default=None, repr=False, compare=False)

    @property
    def num_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def num_channels(self) -> int:
        return sum(len(c) for c in self.channels)

    @property
    def channel_starts(self) -> list[int]:
        """Column of each joint's first channel in :attr:`frames`."""
        if self._starts is None:
            starts, k = [], 0
            for ch in self.channels:
                starts.append(k)
                k += len(ch)
            self._starts = starts
        return self._starts

    @property
    def fps(self) -> float:
        return fps_from_frame_time(self.frame_time)


def fps_from_frame_time(frame_time: float) -> float:
    """``1 / frame_time``, snapped to the whole number a rounded frame time stands for.

    ``Frame Time: 0.016667`` is 60 fps written with 6 decimals; the raw inverse (59.9988) would make
    every resampling slightly off. The snap happens only when the integer rate reproduces the frame
    time to within the precision it was written with (5e-6 s).
    """
    fps = 1.0 / frame_time
    r = round(fps)
    if r > 0 and abs(1.0 / r - frame_time) < 5e-6:
        return float(r)
    return fps
