"""The light network after the arm placement: it corrects the placed pose, not Copy.

The bundled model runs the light network (:class:`~meshret.nets.light.LightRetargeterNet`) on Copy and
the analytic arm placement (:mod:`meshret.nets.arm_placement`) after it; near contacts the placement
puts Copy's arms back (``copy_near_contacts``), and Copy through the same placement scores within a few
hundredths of the model on real pairs (README, "Its output stage"): the network adds little. Trained
*through* the placement (:mod:`meshret.nets.placed`), the residual learned to move the arms before the
stage in ways the stage does not undo. This network turns the order round: the placement runs first,
on Copy, over the whole clip on the target's distance grid (the same function in training and at
inference: teacher pairs keep the placed pose, :mod:`meshret.teacher` ``store_base``), and the network
reads the *placed* pose's own field on the target (where its arms still sink, which contacts it holds)
and predicts a residual on its eight arm joints. Its targets are the refinement's output from that
placed pose, so it learns what ``--refine`` changes there; untrained (zero head) it is Copy through the
placement.

At inference :class:`meshret.retarget.Retargeter` runs :attr:`AfterStageLightRetargeterNet.input_placement`
on Copy, then this network's windows with the placed pose as ``q_base``, then, where the recipe names one
(``output_guard``), :func:`guard_to_base`: the residual undone near the source's contacts and where it
sinks an arm deeper than the placed pose does.

Shapes as :class:`~meshret.nets.light.LightRetargeterNet` (``q_base`` (B, T, 22, 6)); units cm.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from ..registry import ENCODERS
from .light import LightRetargeterNet, validated_placement


@dataclass
class BaseGuardOptions:
    """What of the network's residual is undone after it (recipe ``model.output_guard``), towards the
    placed pose it started from.

    ``near_contacts``: share in [0, 1] undone where the source's hand is near its own body (its contact
    strength α, as the placement's ``copy_near_contacts`` reads it): the placement holds those contacts.
    ``sink_guard``: cm, or None: where an arm ends up deeper inside the target's body than the placed
    pose's (its arm samples' mean depth in the distance grid, per side and frame), it goes back to the
    placed arm, fully at this much more (linear up to it). ``stride``, ``sigma``, ``reach``, ``arm_samples``
    as :class:`~meshret.nets.arm_placement.PlacementOptions`."""

    near_contacts: float = 1.0
    sink_guard: float | None = 2.0
    stride: int = 3
    sigma: float = 5.0
    reach: float = 3.0
    arm_samples: int = 128


def guard_to_base(q, q_base, root, src: dict, tgt: dict, posed_src, layout, opts: BaseGuardOptions,
                  samples=None, sdf=None) -> torch.Tensor:
    """(B, T, 22, 6) ``q`` with its arms moved back towards ``q_base`` where :class:`BaseGuardOptions` say.

    Args:
        q, q_base: (B, T, 22, 6) the network's output and the placed pose it corrected; root (B, T, 3) cm.
        src, tgt: bank selections (B = 1); posed_src: (B, T', S, 4, 3) the source's posed sensors on the
            frames ``every_nth_frame(T, opts.stride)``; layout: the sensor layout (its contact groups).
        samples: ``(rows (1, P, 4, 3), weights (1, P, 22), n_arm)`` the target's surface samples and
            ``sdf`` its :class:`~meshret.body_sdf.BodySDF`; without them the sink guard is left out.
    """
    from ..rotations import rotation_6d_to_matrix
    from ..sensors.fk import rest_positions_from_offsets
    from ..skeleton import CANONICAL_PARENTS
    from .arm_placement import (arm_sample_segments, arms_toward_copy, every_nth_frame, gaussian_smooth,
                                hand_sensor_sides, interpolate_frames, sink_back_share, source_contacts)

    T = q.shape[1]
    idx = every_nth_frame(T, opts.stride)

    def over_clip(x):  # (B, T', 2) on the strided frames -> (B, T, 2), low-passed
        return gaussian_smooth(interpolate_frames(x, idx, T) if len(idx) < T else x, opts.sigma)

    if opts.near_contacts:
        hands, body = layout.contact_groups()
        alpha = torch.stack([source_contacts(posed_src, k, body, src["arm_radius"], opts.reach, src["sensor_valid"],
                                             tgt["sensor_valid"]).alpha
                             for k in hand_sensor_sides(layout.coords(), layout.bones, hands)], 2)
        q = arms_toward_copy(q, q_base, (float(opts.near_contacts) * over_clip(alpha)).clamp(0.0, 1.0))
    if opts.sink_guard is not None and samples is not None and sdf is not None:
        rows, weights, n_arm = samples
        seg, _ = arm_sample_segments(weights[0], rows[0], tgt["offsets"][0], n_arm)
        rest = rest_positions_from_offsets(tgt["offsets"], CANONICAL_PARENTS)
        share = sink_back_share(rotation_6d_to_matrix(q[:, idx]), rotation_6d_to_matrix(q_base[:, idx]), root[:, idx],
                                tgt, rows, weights, n_arm, seg, sdf, rest, opts.sink_guard)
        q = arms_toward_copy(q, q_base, over_clip(share).clamp(0.0, 1.0))
    return q


@ENCODERS.register("meshret_light_after_stage")
class AfterStageLightRetargeterNet(LightRetargeterNet):
    """:class:`LightRetargeterNet` on the arm placement's output (see the module).

    Args:
        input_placement: :class:`~meshret.nets.arm_placement.PlacementOptions` of the placement run on
            Copy before the network (required: without it the network would correct Copy).
        output_guard: :class:`BaseGuardOptions` of :func:`guard_to_base`, run after the network at
            inference (not trained through), or None: the network's output as it is.
        The rest as :class:`LightRetargeterNet` (``output_placement`` must be left out: nothing runs after).
    """

    #: the task and the retargeter pass the placed pose as ``q_base`` (meshret.inference.forward_pass)
    reads_base_pose = True

    def __init__(self, *args, input_placement: dict | None = None, output_guard: dict | None = None, **kwargs):
        from ..errors import ConfigError

        if kwargs.get("output_placement") is not None:
            raise ConfigError("model.output_placement: meshret_light_after_stage runs its placement before the "
                              "network (model.input_placement), not after")
        if input_placement is None:
            raise ConfigError("model.input_placement: meshret_light_after_stage needs the arm placement it runs "
                              "on Copy (PlacementOptions, e.g. the pretrained recipe's output_placement)")
        super().__init__(*args, **kwargs)
        self.input_placement = validated_placement(input_placement, "model.input_placement")
        try:
            self.output_guard = BaseGuardOptions(**dict(output_guard)) if output_guard is not None else None
        except TypeError as exc:
            raise ConfigError(f"model.output_guard: {exc}") from None

    def output_guard_options(self) -> dict | None:
        """The guard run after the network (:class:`BaseGuardOptions` as a dict), or None."""
        return asdict(self.output_guard) if self.output_guard is not None else None

    def input_placement_options(self) -> dict:
        """The placement run on Copy before the network (what ``Retargeter.retarget(place_arms=...)`` takes)."""
        return dict(self.input_placement)

    def after_initial_weights(self) -> None:
        """Called once a run starts from earlier weights (``init_weights``): the head goes back to zero, so
        the run starts at the placed pose with the earlier network's features."""
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)
