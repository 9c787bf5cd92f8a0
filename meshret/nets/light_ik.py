"""The light network with a second head that moves the wrists and elbows, solved by two-bone IK.

The bundled network (:class:`~meshret.nets.light.LightRetargeterNet`) corrects the arms with a residual on
their local rotations. To put a hand on a body sensor it must turn the field's pair vectors (cm, the
hand to the sensor) into shoulder, elbow and wrist rotations: the inverse of the arm's kinematics, which
depends on the body's proportions, and on bodies unlike its training characters the learned inverse
reaches through the torso (README, "A contact term that does not ask a hand to sink"). This network
adds a head whose output *is* a displacement: per side, where the wrist should move and where the elbow
should lean, in the hips' own frame over the target's hip height, and an analytic two-bone solve
(:func:`meshret.nets.arm_placement.solve_arms`, the output stage's; bone lengths kept, the hands' global
orientation kept) turns that into rotations. "Move the hand by the pair vector to its contact" is then
close to linear in the inputs on any body.

Order: the rotation residual of the light network first (its head, loaded from the bundled weights),
then forward kinematics on the target, then the displacement head and the solve. The displacement head
starts at zero, and the solve is run on every frame (``keep_still=False``) so that its gradient reaches
the head from the start; at zero displacement it reproduces the residual's pose (to the reach clamp's
1e-3 cm; a test checks it), so ``init_weights: pretrained`` starts at the bundled network's output.

Reads the target's bone offsets (``reads_target_offsets``: :func:`meshret.inference.forward_pass` and
:class:`meshret.retarget.Retargeter` pass ``offsets_tgt``, which the light network's ``forward`` hands on
to :meth:`IKLightRetargeterNet.temporal_head`). Costs: the light network's 2.2 MFLOP per frame,
plus one forward kinematics of 22 joints and two two-bone solves (a few kFLOP).

Shapes as :class:`~meshret.nets.light.LightRetargeterNet`; ``offsets_tgt`` (B, 22, 3) cm; units cm.
"""

from __future__ import annotations

import torch
from torch import nn

from ..kinematics import forward_kinematics
from ..registry import ENCODERS
from ..rotations import matrix_to_6d, rotation_6d_to_matrix
from ..skeleton import CANONICAL_PARENTS, JOINT_INDEX
from .arm_placement import SIDES, solve_arms
from .light import LightRetargeterNet

#: per side: the wrist's displacement and the elbow's (3 each)
IK_OUTPUTS = len(SIDES) * 2 * 3


def hips_frame_displacements(raw: torch.Tensor, hips_rotation: torch.Tensor, hip_height: torch.Tensor) -> torch.Tensor:
    """(B, T, 2, 2, 3) head outputs in the hips' frame over hip height -> the same displacements in cm,
    in world axes: ``R_hips · raw · h`` (hips_rotation (B, T, 3, 3), hip_height (B,) cm)."""
    return torch.einsum("btij,btsvj->btsvi", hips_rotation, raw) * hip_height.reshape(-1, 1, 1, 1, 1)


def arm_joint_positions(g_pos: torch.Tensor, name: str) -> torch.Tensor:
    """(B, T, 22, 3) global joint positions -> (B, T, 2, 3) the left and right ``name`` joint ('Hand', ...)."""
    return torch.stack([g_pos[:, :, JOINT_INDEX[f"{side}{name}"]] for side in SIDES], 2)


@ENCODERS.register("meshret_light_ik")
class IKLightRetargeterNet(LightRetargeterNet):
    """:class:`LightRetargeterNet` whose arms are then moved by a displacement head and two-bone IK (see the
    module). Args as :class:`LightRetargeterNet`."""

    #: forward_pass and the retargeter pass the target's bone offsets (``offsets_tgt``)
    reads_target_offsets = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.ik_head = nn.Linear(self.head.in_features, IK_OUTPUTS)
        nn.init.zeros_(self.ik_head.weight)
        nn.init.zeros_(self.ik_head.bias)

    @staticmethod
    def initial_state(state: dict) -> dict:
        """A light network's task ``state_dict`` as this network's: the displacement head at zero (the run
        starts at that network's output; ``init_weights: pretrained``). A state that has the head keeps it."""
        if "net.ik_head.weight" in state or "net.head.weight" not in state:
            return state
        d = state["net.head.weight"].shape[1]
        ref = state["net.head.weight"]
        return {**state, "net.ik_head.weight": ref.new_zeros(IK_OUTPUTS, d), "net.ik_head.bias": ref.new_zeros(IK_OUTPUTS)}

    def temporal_head(self, h, q_src, root_src, hip_src, hip_tgt, q_base=None, offsets_tgt=None) -> dict[str, torch.Tensor]:
        """As :meth:`LightRetargeterNet.temporal_head`, then the displacement head and the solve.

        ``offsets_tgt``: (B, 22, 3) the target's bone offsets, cm (required)."""
        from .retargeter import retarget_root

        if offsets_tgt is None:
            raise ValueError("meshret_light_ik: temporal_head needs the target's bone offsets (offsets_tgt)")
        B, T = q_src.shape[:2]
        z = self.temporal_latents(h)
        q = self.arm_residual(z, q_src if q_base is None else q_base)
        root = retarget_root(root_src, hip_src, hip_tgt)
        R = rotation_6d_to_matrix(q)
        g_rot, g_pos = forward_kinematics(R, root, offsets_tgt[:, None], CANONICAL_PARENTS)
        move = hips_frame_displacements(self.ik_head(z).reshape(B, T, len(SIDES), 2, 3), g_rot[:, :, 0], hip_tgt)
        goal = arm_joint_positions(g_pos, "Hand") + move[:, :, :, 0]
        hint = arm_joint_positions(g_pos, "ForeArm") + move[:, :, :, 1]
        R = solve_arms(R, g_rot, g_pos, goal, hint, keep_still=False)
        return {"q": matrix_to_6d(R), "root": root}
