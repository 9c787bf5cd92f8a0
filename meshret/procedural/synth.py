"""Turn an :class:`~meshret.procedural.actions.ActionPlan` into a 30 fps :class:`~meshret.motion.Motion` on one body.

Keyframes are solved on the body (:mod:`meshret.procedural.solve`), then every frame interpolates the two
surrounding keyframes' local rotations by slerp with a smoothstep ease (so a held contact is held
exactly between two contact keys that share a pose, and motion starts and stops softly). The root
stays over the rest hips; its height follows the feet so the lower foot stays on its rest height
(knee bends and stepping in place lower or keep the hips instead of floating the feet).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..kinematics import forward_kinematics
from ..motion import Motion
from ..rotations import slerp_matrices
from ..skeleton import CANONICAL_PARENTS, JOINT_INDEX
from .actions import ActionPlan
from .solve import BodyModel, solve_keyframes

FEET = [JOINT_INDEX[n] for n in ("LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase")]


@dataclass
class SynthClip:
    """A synthesised clip and what it should satisfy.

    Attributes:
        motion: the clip, 30 fps by default.
        contact_frames: (T,) bool, frames where the plan asks for contact (held contact keys).
        goal_error: the largest palm-to-target distance over the contact keys, cm (inf if unsolved).
    """

    motion: Motion
    contact_frames: torch.Tensor
    goal_error: float


def _ease(t: torch.Tensor) -> torch.Tensor:
    return t * t * (3 - 2 * t)


def synthesize(body: BodyModel, plan: ActionPlan, fps: float = 30.0) -> SynthClip:
    """Solve and interpolate a plan on one body."""
    keys = plan.keyframes
    rots, err = solve_keyframes(body, keys, return_report=True)
    times = torch.tensor([k.t for k in keys], dtype=torch.float32)
    T = int(round(plan.duration * fps)) + 1
    t = torch.arange(T, dtype=torch.float32) / fps
    seg = torch.searchsorted(times, t, right=True).clamp(1, len(keys) - 1) - 1
    t0, t1 = times[seg], times[seg + 1]
    u = _ease(((t - t0) / (t1 - t0).clamp(min=1e-6)).clamp(0, 1))
    local = slerp_matrices(rots[seg], rots[seg + 1], u[:, None].expand(-1, 22))
    root = body.rest[0].expand(T, 3).clone()
    _, pos = forward_kinematics(local, root, body.offsets, CANONICAL_PARENTS)
    rest_floor = body.rest[FEET, 1].min()
    root[:, 1] += rest_floor - pos[:, FEET, 1].min(dim=1).values
    contact_key = torch.tensor([bool(k.goals) and all(getattr(g, "offset", 0.0) < 1.0 and getattr(g, "gap", 0.0) < 1.0
                                                     for g in k.goals.values()) for k in keys])
    # a frame is a contact frame when it lies between two consecutive contact keys (or on one)
    on_key = (t[:, None] - times[None]).abs().min(dim=1)
    contact = (contact_key[seg] & contact_key[seg + 1]) | (contact_key[on_key.indices] & (on_key.values < 0.5 / fps))
    goal_error = float(err[contact_key].max()) if contact_key.any() else 0.0
    motion = Motion(root, local, fps, name=f"{plan.action}_{plan.variation:02d}")
    return SynthClip(motion, contact, goal_error)
