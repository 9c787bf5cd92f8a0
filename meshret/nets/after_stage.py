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
on Copy, then this network's windows with the placed pose as ``q_base``, and no stage after.

Shapes as :class:`~meshret.nets.light.LightRetargeterNet` (``q_base`` (B, T, 22, 6)); units cm.
"""

from __future__ import annotations

from torch import nn

from ..registry import ENCODERS
from .light import LightRetargeterNet, validated_placement


@ENCODERS.register("meshret_light_after_stage")
class AfterStageLightRetargeterNet(LightRetargeterNet):
    """:class:`LightRetargeterNet` on the arm placement's output (see the module).

    Args:
        input_placement: :class:`~meshret.nets.arm_placement.PlacementOptions` of the placement run on
            Copy before the network (required: without it the network would correct Copy).
        The rest as :class:`LightRetargeterNet` (``output_placement`` must be left out: nothing runs after).
    """

    #: the task and the retargeter pass the placed pose as ``q_base`` (meshret.inference.forward_pass)
    reads_base_pose = True

    def __init__(self, *args, input_placement: dict | None = None, **kwargs):
        from ..errors import ConfigError

        if kwargs.get("output_placement") is not None:
            raise ConfigError("model.output_placement: meshret_light_after_stage runs its placement before the "
                              "network (model.input_placement), not after")
        if input_placement is None:
            raise ConfigError("model.input_placement: meshret_light_after_stage needs the arm placement it runs "
                              "on Copy (PlacementOptions, e.g. the pretrained recipe's output_placement)")
        super().__init__(*args, **kwargs)
        self.input_placement = validated_placement(input_placement, "model.input_placement")

    def input_placement_options(self) -> dict:
        """The placement run on Copy before the network (what ``Retargeter.retarget(place_arms=...)`` takes)."""
        return dict(self.input_placement)

    def after_initial_weights(self) -> None:
        """Called once a run starts from earlier weights (``init_weights``): the head goes back to zero, so
        the run starts at the placed pose with the earlier network's features."""
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)
