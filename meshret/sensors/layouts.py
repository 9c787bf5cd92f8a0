"""Sensor layouts: the semantic coordinates ``(b, l, φ)`` shared by every character.

A layout is an object with

- ``bones``: the bone table (tuple of :class:`~meshret.sensors.bones.Bone`), ``b`` indexes it;
- ``coords() -> (S, 3)`` float32 tensor of ``(bone index, l, φ)``, ``l ∈ [0, 1)`` along the bone,
  ``φ ∈ [0, 2π)`` around it (0 = the character's forward side);
- ``parts() -> (S,)`` long tensor: the body part (index into :data:`meshret.skeleton.BODY_PARTS`)
  of every sensor, the part of its bone;
- ``key``: a string that names the layout and its arguments (cache key).

Registered in :data:`meshret.registry.SENSOR_LAYOUTS` (build with ``{type: NAME, **kwargs}``):

``paper``      18 bones × l ∈ {0, .25, .5, .75} × φ ∈ {0, .5π, π, 1.5π} = 288 sensors (the paper)
``phi_half``   φ ∈ {0, π}: 144 sensors (the φ-half ablation)
``l_half``     l ∈ {0, .5}: 144 sensors (the l-half ablation)
``grid``       any ``bones`` × ``ls`` × ``phis`` (``phis`` in radians, or ``n_phi`` evenly spaced)
``custom``     an explicit list of ``coords`` rows ``[b, l, φ]`` (and optional ``bones``)

Sensor order is bone-major, then ``l``, then ``φ`` (``s = (b · n_l + i_l) · n_φ + i_φ``).

A new layout: subclass :class:`SensorLayout` (implement ``coords``) and register it::

    from meshret.registry import SENSOR_LAYOUTS
    from meshret.sensors.layouts import SensorLayout

    @SENSOR_LAYOUTS.register("arms_dense")
    class ArmsDense(SensorLayout):
        def __init__(self, n_phi: int = 8):
            super().__init__(bones=["LeftArm", "LeftForeArm", "RightArm", "RightForeArm"], name=f"arms_dense{n_phi}")
            self.n_phi = n_phi
        def coords(self):
            ...
"""

from __future__ import annotations

import hashlib
import math

import torch

from ..registry import SENSOR_LAYOUTS
from ..skeleton import ARM_PARTS, HAND_BONES
from .bones import Bone, bone_parts, resolve_bones

PAPER_LS = (0.0, 0.25, 0.5, 0.75)
PAPER_PHIS = (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi)


class SensorLayout:
    """Base class: a bone table and semantic coordinates. Subclasses implement :meth:`coords`."""

    def __init__(self, bones=None, name: str | None = None):
        self.bones: tuple[Bone, ...] = resolve_bones(bones)
        self.name = name or type(self).__name__

    def coords(self) -> torch.Tensor:  # pragma: no cover - interface
        raise NotImplementedError

    def parts(self) -> torch.Tensor:
        """(S,) long body-part index of every sensor."""
        return bone_parts(self.bones)[self.coords()[:, 0].long()]

    @property
    def num_sensors(self) -> int:
        return int(self.coords().shape[0])

    @property
    def num_bones(self) -> int:
        return len(self.bones)

    @property
    def key(self) -> str:
        """Name plus a hash of the coordinates and bone table (cache key; changes when either does)."""
        h = hashlib.sha1(self.coords().numpy().tobytes())
        h.update(repr(self.bones).encode())
        return f"{self.name}-{h.hexdigest()[:10]}"

    def contact_groups(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(K,) hand sensors and (L,) body sensors of the Contact Error: see :func:`contact_sensor_groups`."""
        return contact_sensor_groups(self.coords(), self.parts(), self.bones)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, sensors={self.num_sensors}, bones={self.num_bones})"


def contact_sensor_groups(coords: torch.Tensor, parts: torch.Tensor, bones) -> tuple[torch.Tensor, torch.Tensor]:
    """The Contact Error's sensor groups, chosen by bone *name* in the layout's own bone table.

    Args:
        coords: (S, 3) semantic coordinates ``(b, l, φ)``; ``b`` indexes ``bones``.
        parts: (S,) body part of every sensor.
        bones: the layout's bone table (:class:`~meshret.sensors.bones.Bone` records, or their names).

    Returns:
        ``(hands, body)``: (K,) long indices of the sensors on the bones named in
        :data:`meshret.skeleton.HAND_BONES` (the observers) and (L,) of the sensors on no arm part
        (:data:`meshret.skeleton.ARM_PARTS`; the targets).
    """
    names = [getattr(b, "name", b) for b in bones]
    hand_bones = torch.tensor([i for i, n in enumerate(names) if n in HAND_BONES], dtype=torch.long)
    hand = torch.isin(coords[:, 0].long(), hand_bones)
    body = ~torch.isin(parts.long(), torch.tensor(ARM_PARTS, dtype=torch.long))
    return hand.nonzero()[:, 0], body.nonzero()[:, 0]


class GridLayout(SensorLayout):
    """Every bone × every ``l`` × every ``φ``.

    Args:
        bones: bone names of :data:`~meshret.sensors.bones.BONES` (or Bone/dict entries); default all 18.
        ls: origin parameters along the bone, each in [0, 1).
        phis: ray angles in radians (0 = forward); ignored when ``n_phi`` is given.
        n_phi: number of evenly spaced angles ``2πk/n_phi``.
        name: layout name (cache key prefix).
    """

    def __init__(self, bones=None, ls=PAPER_LS, phis=PAPER_PHIS, n_phi: int | None = None, name: str = "grid"):
        super().__init__(bones, name)
        self.ls = tuple(float(x) for x in ls)
        self.phis = tuple(2 * math.pi * k / n_phi for k in range(n_phi)) if n_phi else tuple(float(p) for p in phis)
        for l in self.ls:
            if not 0.0 <= l <= 1.0:
                raise ValueError(f"{name}: l = {l} is outside [0, 1]")
        self._coords = torch.tensor(
            [(b, l, p) for b in range(len(self.bones)) for l in self.ls for p in self.phis], dtype=torch.float32
        ).reshape(-1, 3)

    def coords(self) -> torch.Tensor:
        return self._coords.clone()


class CoordsLayout(SensorLayout):
    """An explicit list of ``(b, l, φ)`` rows."""

    def __init__(self, coords, bones=None, name: str = "custom"):
        super().__init__(bones, name)
        c = torch.as_tensor(coords, dtype=torch.float32).reshape(-1, 3)
        if c.numel() and (c[:, 0].min() < 0 or c[:, 0].max() >= len(self.bones) or (c[:, 0] != c[:, 0].round()).any()):
            raise ValueError(f"{name}: bone indices must be integers in 0..{len(self.bones) - 1}")
        self._coords = c

    def coords(self) -> torch.Tensor:
        return self._coords.clone()


@SENSOR_LAYOUTS.register("paper")
def paper() -> GridLayout:
    """The paper's 288 sensors: 18 bones × l ∈ {0, .25, .5, .75} × φ ∈ {0, .5π, π, 1.5π}."""
    return GridLayout(name="paper")


@SENSOR_LAYOUTS.register("phi_half")
def phi_half() -> GridLayout:
    """φ-half ablation: φ ∈ {0, π} (144 sensors)."""
    return GridLayout(phis=(0.0, math.pi), name="phi_half")


@SENSOR_LAYOUTS.register("l_half")
def l_half() -> GridLayout:
    """l-half ablation: l ∈ {0, .5} (144 sensors)."""
    return GridLayout(ls=(0.0, 0.5), name="l_half")


SENSOR_LAYOUTS.register("grid")(GridLayout)
SENSOR_LAYOUTS.register("custom")(CoordsLayout)


def as_layout(layout) -> SensorLayout:
    """A layout object from a layout, a registered name or a ``{type: NAME, ...}`` node."""
    if isinstance(layout, SensorLayout):
        return layout
    if hasattr(layout, "coords") and hasattr(layout, "bones") and not isinstance(layout, (str, dict)):
        return layout
    return SENSOR_LAYOUTS.build(layout, path="sensors.layout")
