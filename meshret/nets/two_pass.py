"""Two passes of the light network: the second reads the field of the first pass's own output.

The bundled network (:class:`~meshret.nets.light.LightRetargeterNet`) reads the *Copy* pose's field on
the target and predicts the arms' correction in one go. On bodies unlike its training characters that
correction reaches the source's contacts through the torso (README, "A contact term that does not ask a
hand to sink"): the network never sees the pose it outputs, so it cannot tell that its arm now sinks.
This network runs it twice. Pass 1 (:attr:`TwoPassLightRetargeterNet.first`, frozen: the weights it was
started from) corrects Copy as the bundled network does; pass 2 (this module's own weights, the same
architecture) reads the same source inputs and the *first pass's output* as its base pose: that pose's
posed sensors, its field on the source's pairs and their heights above the target's surface (negative
where an arm of the first pass's output is inside the body), and adds a residual on the eight arm
joints to it. Untrained (zero head) it is the first pass exactly (a test checks it).

Training (:meth:`meshret.task.MeshRetTask.loss_context`) runs pass 1 without gradients on each batch and
pass 2 on its output, with the recipe's losses on pass 2's output ("q_src", the pose ``rec`` and
``smooth`` keep near, is the first pass's output). At inference :class:`meshret.retarget.Retargeter`
runs pass 1 over the clip, then pass 2 with its output as ``q_base``, then the output stage
(``output_placement``) as after the bundled network.

Costs: twice the light network's (2 × 2.2 MFLOP per frame in the networks, 2 × 1.0 in the target's
sensor FK). Shapes as :class:`~meshret.nets.light.LightRetargeterNet` (``q_base`` (B, T, 22, 6)); units cm.
"""

from __future__ import annotations

import torch

from ..registry import ENCODERS
from .light import LightRetargeterNet


@ENCODERS.register("meshret_light_two_pass")
class TwoPassLightRetargeterNet(LightRetargeterNet):
    """:class:`LightRetargeterNet` on the output of a frozen first pass of itself (see the module).

    Args: as :class:`LightRetargeterNet`; the first pass is built with the same sizes (and
        ``feature_stride``) and no output stage.
    """

    #: the task and the retargeter pass the first pass's output as ``q_base``
    reads_base_pose = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        first = {k: v for k, v in kwargs.items() if k != "output_placement"}
        self.first = LightRetargeterNet(*args, **first)
        self.first.requires_grad_(False)

    def train(self, mode: bool = True):
        """As ``nn.Module.train``; the frozen first pass always stays in evaluation mode."""
        super().train(mode)
        self.first.eval()
        return self

    def first_pass(self) -> LightRetargeterNet:
        """The frozen network whose output this one corrects (what the task and the retargeter run first)."""
        return self.first

    @staticmethod
    def initial_state(state: dict) -> dict:
        """A one-pass light network's task ``state_dict`` (``net.*``, ``disc.*``) as this network's: its weights
        for both passes, the second pass's head at zero (the run starts at the first pass's output;
        ``init_weights: pretrained`` starts from the bundled network). A two-pass state is returned as it is
        (a run started from an earlier two-pass run keeps its second pass)."""
        if any(k.startswith("net.first.") for k in state):
            return state
        nets = {k: v for k, v in state.items() if k.startswith("net.")}
        heads = {k: torch.zeros_like(state[k]) for k in ("net.head.weight", "net.head.bias") if k in state}
        return {**state, **heads, **{"net.first." + k[4:]: v for k, v in nets.items()}}
