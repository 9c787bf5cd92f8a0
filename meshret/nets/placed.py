"""The light network with the arm placement as its output stage, trained through it.

Students of the refinement (:mod:`meshret.teacher`) trained on this CPU learn one average arm
correction, not the teacher's per-frame hand placement (README, "Learning from the refinement"); the
analytic placement (:mod:`meshret.nets.arm_placement`) does place the hands per frame but, run after
such a student, pulls arms that were moved out of the body back into it. This network makes the
placement a layer: the light network's arm residual (:class:`~meshret.nets.light.LightRetargeterNet`)
is followed by the placement's contact transfer and two-bone solve, differentiable in the pose, and the
losses read the placed pose, so the residual is trained to be what the placement should start from
(elbows out of the body, shoulders where the teacher has them) while the placement holds the hands on
the source's contacts.

By default only the contact transfer runs inside the network (``push: false``): it reads the posed
sensors alone, so training (30-frame windows of many targets) and inference (a whole clip, one target)
compute the same function; the push-out is left to the residual and the penetration losses. With
``push: true`` the push-out runs inside too, in training on each target's surface samples (the body
samples' tangent planes stand in for the distance grid a batch of many targets does not have). At
inference :class:`meshret.retarget.Retargeter` runs the network's windows without the stage and the
stage once over the whole clip (its Gaussian over time then sees the clip, not a window's edges);
:attr:`PlacedLightRetargeterNet.placement` are its options.

Shapes as :class:`~meshret.nets.light.LightRetargeterNet`; units cm.
"""

from __future__ import annotations

from dataclasses import asdict

from ..registry import ENCODERS, SENSOR_LAYOUTS
from .arm_placement import PlacementOptions, place_arms
from .light import LightRetargeterNet, validated_placement


@ENCODERS.register("meshret_light_placed")
class PlacedLightRetargeterNet(LightRetargeterNet):
    """:class:`LightRetargeterNet` then the arm placement (see the module).

    Args:
        placement: :class:`~meshret.nets.arm_placement.PlacementOptions` of the output stage (default:
            contact transfer only, ``push: false``).
        layout: the sensor layout whose contact groups the stage reads (the recipe's ``layout``).
        The rest as :class:`LightRetargeterNet`.
    """

    #: the task passes the characters' geometry dicts (``src_geometry``, ``tgt_geometry``) to forward
    reads_geometry = True

    @property
    def reads_samples(self) -> bool:
        """Whether the stage inside reads the targets' surface samples (its push-out runs in training)."""
        return bool(self.placement.push)

    def __init__(self, *args, placement: dict | None = None, layout: str | dict = "paper", **kwargs):
        super().__init__(*args, **kwargs)
        self.placement = PlacementOptions(**validated_placement({"push": False, **dict(placement or {})},
                                                                "model.placement"))
        self.sensor_layout = SENSOR_LAYOUTS.build(layout, path="model.layout")

    def placement_options(self) -> dict:
        """The output stage's options as a plain dict (what ``Retargeter.retarget(place_arms=...)`` takes):
        the trained stage's, updated by ``output_placement`` where the recipe gives one (e.g. a push-out at
        inference)."""
        return {**asdict(self.placement), **(self.output_placement or {})}

    def forward(self, *args, src_geometry: dict | None = None, tgt_geometry: dict | None = None, **kwargs):
        """As :meth:`LightRetargeterNet.forward`, then the placement on the output rotations.

        ``src_geometry``, ``tgt_geometry``: the characters' bank dicts (``sensors``, ``sensor_weights``,
        ``sensor_valid``, ``offsets``, ``arm_radius``; batch B); without them the stage is left out. With
        ``push`` the stage also reads ``tgt_geometry["samples"]`` = ``(rows (B, P, 4, 3), weights (B, P, 22),
        n_arm)``, each item's surface samples (the task adds them, :attr:`reads_samples`): the push-out
        then reads the body samples' tangent planes (a batch of many targets has no single distance grid)."""
        out = super().forward(*args, **kwargs)
        if src_geometry is None or tgt_geometry is None:
            return out
        samples = tgt_geometry.get("samples") if self.placement.push else None
        q = place_arms(out["q"], out["root"], src_geometry, tgt_geometry, kwargs["posed_src"], self.sensor_layout,
                       samples, self.placement, q_copy=args[0] if args else kwargs.get("q_src"))
        return {**out, "q": q}
