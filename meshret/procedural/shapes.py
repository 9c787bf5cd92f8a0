"""Procedural body shapes: interpretable proportions (:class:`BodyShape`), named presets, a population's shapes."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import InvalidValueError

__all__ = ["BodyShape", "PRESETS", "population_shapes"]


@dataclass
class BodyShape:
    """Interpretable body proportions; the defaults are an average adult.

    Every parameter but ``height_cm`` and ``belly`` is a multiplier of the average proportion (1.0).

    Attributes:
        height_cm: standing height (feet to top of head), cm; 90..260.
        head_scale: head size (1.6+ is a cartoon head); 0.7..2.0.
        leg_ratio: leg length relative to the torso (0.75 short, 1.25 long); 0.6..1.4.
        arm_ratio: arm length (1.3 is long arms); 0.7..1.5.
        shoulder_width: shoulder breadth; 0.7..1.5.
        hip_width: pelvis breadth and leg spacing; 0.7..1.6.
        limb_thickness: girth of limbs (and, more mildly, of the torso): 0.65 skinny .. 1.8 obese.
        belly: 0 none .. 1 big belly (pushes the front of the abdomen out).
        chest: chest depth (pectorals/bust); 0.7..1.5.
        neck_length: neck length; 0.4..1.8.
    """

    height_cm: float = 172.0
    head_scale: float = 1.0
    leg_ratio: float = 1.0
    arm_ratio: float = 1.0
    shoulder_width: float = 1.0
    hip_width: float = 1.0
    limb_thickness: float = 1.0
    belly: float = 0.1
    chest: float = 1.0
    neck_length: float = 1.0

    #: Hard limits (inclusive) checked on construction.
    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {
        "height_cm": (90.0, 260.0), "head_scale": (0.7, 2.0), "leg_ratio": (0.6, 1.4),
        "arm_ratio": (0.7, 1.5), "shoulder_width": (0.7, 1.5), "hip_width": (0.7, 1.6),
        "limb_thickness": (0.6, 1.9), "belly": (0.0, 1.0), "chest": (0.7, 1.5), "neck_length": (0.4, 1.8),
    }

    def __post_init__(self) -> None:
        for name, (lo, hi) in self.LIMITS.items():
            v = float(getattr(self, name))
            if not np.isfinite(v) or not lo <= v <= hi:
                raise InvalidValueError(f"BodyShape.{name} = {v!r} is outside [{lo}, {hi}]")
            setattr(self, name, v)

    def replace(self, **changes) -> "BodyShape":
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def preset(cls, name: str) -> "BodyShape":
        """One of :data:`PRESETS` by name."""
        try:
            return PRESETS[name].replace()
        except KeyError:
            raise InvalidValueError(f"unknown body preset {name!r}; presets are {sorted(PRESETS)}") from None

    @classmethod
    def random(cls, rng=None, style: str | None = None) -> "BodyShape":
        """A random shape, deterministic given ``rng`` (a ``numpy.random.Generator`` or an int seed).

        ``style=None`` samples every parameter independently over a wide range (heights 100..240 cm,
        a third of the heads cartoon-sized, skinny to obese, no belly to a big one); ``style`` naming a
        preset samples around that preset (about ±7 % on each multiplier, ±6 % on the height).
        """
        rng = np.random.default_rng(rng)
        if style is not None:
            base = cls.preset(style)
            d = {}
            for name, (lo, hi) in cls.LIMITS.items():
                v = getattr(base, name)
                if name == "belly":
                    v = v + rng.uniform(-0.1, 0.1)
                elif name == "height_cm":
                    v = v * rng.uniform(0.94, 1.06)
                else:
                    v = v * rng.uniform(0.93, 1.07)
                d[name] = float(np.clip(v, lo, hi))
            return cls(**d)
        cartoon = rng.random() < 0.3
        return cls(
            height_cm=float(rng.uniform(100.0, 240.0)),
            head_scale=float(rng.uniform(1.2, 1.8) if cartoon else rng.uniform(0.88, 1.15)),
            leg_ratio=float(rng.uniform(0.7, 0.95) if cartoon else rng.uniform(0.82, 1.22)),
            arm_ratio=float(rng.uniform(0.85, 1.35)),
            shoulder_width=float(rng.uniform(0.82, 1.35)),
            hip_width=float(rng.uniform(0.85, 1.35)),
            limb_thickness=float(np.exp(rng.uniform(np.log(0.68), np.log(1.75)))),
            belly=float(rng.beta(0.8, 1.8)),
            chest=float(rng.uniform(0.82, 1.35)),
            neck_length=float(rng.uniform(0.55, 1.5)),
        )


#: Named shapes (see :meth:`BodyShape.preset`).
PRESETS: dict[str, BodyShape] = {
    "average": BodyShape(),
    "skinny": BodyShape(height_cm=170.0, limb_thickness=0.68, shoulder_width=0.92, hip_width=0.9, belly=0.0,
                        chest=0.85, neck_length=1.15),
    "obese": BodyShape(height_cm=165.0, limb_thickness=1.7, hip_width=1.35, shoulder_width=1.12, belly=1.0,
                       chest=1.25, neck_length=0.7),
    "child": BodyShape(height_cm=105.0, head_scale=1.4, leg_ratio=0.86, arm_ratio=0.92, shoulder_width=0.9,
                       hip_width=0.92, limb_thickness=0.95, belly=0.35, chest=0.9, neck_length=0.8),
    "giant": BodyShape(height_cm=240.0, head_scale=0.88, shoulder_width=1.25, hip_width=1.15,
                       limb_thickness=1.3, belly=0.25, chest=1.2, neck_length=0.9),
    "cartoon": BodyShape(height_cm=120.0, head_scale=1.75, leg_ratio=0.75, arm_ratio=1.05, shoulder_width=0.95,
                         limb_thickness=1.1, belly=0.3, neck_length=0.8),
    "long_arms": BodyShape(height_cm=174.0, arm_ratio=1.32, shoulder_width=1.0, limb_thickness=0.85,
                           belly=0.0, leg_ratio=1.05),
    "broad": BodyShape(height_cm=188.0, shoulder_width=1.35, chest=1.35, limb_thickness=1.35, hip_width=1.05,
                       belly=0.05, neck_length=0.85),
}


def population_shapes(n: int, seed: int = 0) -> list[tuple[str, BodyShape]]:
    """The (style, shape) list :func:`~meshret.procedural.bodies.make_population` builds: presets (jittered), then random.

    For ``n >= 8`` the heights are adjusted, if needed, so that they span at least 0.59x .. 1.42x
    their median (the tallest is raised, the shortest lowered).
    """
    rng = np.random.default_rng([int(seed), 4242])
    names = list(PRESETS)
    out: list[tuple[str, BodyShape]] = []
    for i in range(n):
        if i < len(names):
            style = names[i]
            shape = BodyShape.random(rng, style=style) if seed else PRESETS[style].replace()
        else:
            style = "random"
            shape = BodyShape.random(rng)
        out.append((style, shape))
    if n >= 8:
        heights = np.array([s.height_cm for _, s in out])
        med = float(np.median(heights))
        lo, hi = int(heights.argmin()), int(heights.argmax())
        if heights[hi] < 1.42 * med:
            out[hi] = (out[hi][0], out[hi][1].replace(height_cm=float(min(1.42 * med, 260.0))))
        if heights[lo] > 0.59 * med:
            out[lo] = (out[lo][0], out[lo][1].replace(height_cm=float(max(0.59 * med, 90.0))))
    return out
