"""Posture metrics: does the retargeted motion keep what a viewer sees of the source's posture?

Penetration, contacts and jitter are blind to a body folded forward: refinement can bend the spine
90° to pull the arms out of a belly and score well on all three (issue 15). Two measures see it:

- **Hand-direction cosine** (:func:`hand_direction_cosine`): for each frame, the cosine between the
  source's and the target's directions of the vectors hand → head (each hand) and left hand → right
  hand, in world space (retargeting keeps the root's facing), averaged over the three vectors; the
  clip's figure is the mean over frames. 1 when the hands are where the source's are relative to the
  head and to each other, whatever the proportions; a torso folded 90° forward drops it to ~0.4.
- **Torso deviation** (:func:`torso_deviation`): per frame, the largest angle (degrees) between the
  global rotations of the hips and spine joints (:data:`TORSO_JOINTS`) in the output and in Copy
  (the source's local rotations on the target, whose global torso orientation is the source's).
  Report its maximum and mean over frames: an upright source must stay upright.

Registered in :data:`meshret.registry.METRICS` (the evaluation table's columns; the classes are in
:mod:`.accumulators`): ``hand_cosine`` (:class:`~.accumulators.HandDirectionCosine`, mean over frames),
``torso_deviation`` (:class:`~.accumulators.TorsoDeviation`, mean over frames of the per-frame largest
angle, degrees) and ``torso_deviation_max`` (:class:`~.accumulators.TorsoDeviationMax`, the largest over
frames). They read the source clip's joints on the source and the global rotations of
the row and of Copy, which ``meshret evaluate`` provides and the task's validation does not (there
they are left out).
"""

from __future__ import annotations


import torch

from ..skeleton import JOINT_INDEX

#: Joints whose global orientation :func:`torso_deviation` compares with Copy's.
TORSO_JOINTS: tuple[str, ...] = ("Hips", "Spine", "Spine1", "Spine2")
_L, _R, _HEAD = JOINT_INDEX["LeftHand"], JOINT_INDEX["RightHand"], JOINT_INDEX["Head"]


def hand_vectors(joints: torch.Tensor) -> torch.Tensor:
    """(*B, T, 22, 3) global joint positions (cm) -> (*B, T, 3, 3): left hand → head, right hand → head,
    left hand → right hand."""
    lh, rh, head = joints[..., _L, :], joints[..., _R, :], joints[..., _HEAD, :]
    return torch.stack([head - lh, head - rh, rh - lh], -2)


def hand_direction_cosine_per_frame(source_joints: torch.Tensor, target_joints: torch.Tensor) -> torch.Tensor:
    """(*B, T, 22, 3) source and target joint positions -> (*B, T) mean cosine of the three hand vectors."""
    a, b = hand_vectors(source_joints), hand_vectors(target_joints)
    return torch.nn.functional.cosine_similarity(a, b, dim=-1, eps=1e-6).mean(-1)


def hand_direction_cosine(source_joints: torch.Tensor, target_joints: torch.Tensor) -> torch.Tensor:
    """Mean over frames of :func:`hand_direction_cosine_per_frame` (a scalar tensor)."""
    return hand_direction_cosine_per_frame(source_joints, target_joints).mean()


def rotation_angle_deg(R1: torch.Tensor, R2: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations -> (...) the angle of ``R1 R2ᵀ`` in degrees.

    ``2 asin(|R1 − R2|_F / √8)``: exact for rotations (``|R1 − R2|_F² = 8 sin²(θ/2)``), 0 for equal
    matrices and well conditioned at small angles, where ``acos((tr(R1 R2ᵀ) − 1) / 2)`` in float32 reads
    a few hundredths of a degree for two copies of one rotation.
    """
    d = torch.linalg.matrix_norm(R1 - R2) / (8.0 ** 0.5)
    return torch.rad2deg(2.0 * torch.asin(d.clamp(0.0, 1.0)))


def torso_deviation(global_rot: torch.Tensor, copy_global_rot: torch.Tensor,
                    joints: tuple[str, ...] = TORSO_JOINTS) -> torch.Tensor:
    """(*B, T, 22, 3, 3) global rotations of the output and of Copy -> (*B, T) degrees: the largest angle
    over ``joints`` between the two, per frame."""
    idx = [JOINT_INDEX[n] for n in joints]
    return rotation_angle_deg(global_rot[..., idx, :, :], copy_global_rot[..., idx, :, :]).amax(-1)


def posture_summary(source_joints, target_joints, global_rot, copy_global_rot) -> dict:
    """The clip's figures: ``hand_cosine`` (mean), ``torso_dev_max`` and ``torso_dev_mean`` (degrees)."""
    dev = torso_deviation(global_rot, copy_global_rot)
    cos = hand_direction_cosine(source_joints, target_joints)
    return {"hand_cosine": float(cos), "torso_dev_max": float(dev.max()) if dev.numel() else 0.0,
            "torso_dev_mean": float(dev.mean()) if dev.numel() else 0.0}


__all__ = ["TORSO_JOINTS", "hand_vectors", "hand_direction_cosine", "hand_direction_cosine_per_frame",
           "rotation_angle_deg", "torso_deviation", "posture_summary"]
