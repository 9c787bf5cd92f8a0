"""Posing a character for evaluation: joint positions (FK) and skinned vertices (LBS) of a clip.

Units are centimetres. Rotations are local joint rotations in the skeleton's world-aligned rest
frame, ``(T, N, 3, 3)`` matrices (``(T, N, 6)`` 6D rotations are accepted too); ``root`` is the world
position of the root joint per frame. Skinning folds the weights into one matrix multiply per
frame (:func:`meshret.kinematics.expand_points` / :func:`~meshret.kinematics.lbs_points`) and
runs over chunks of frames, so a long clip never holds more than ``chunk`` frames of temporaries.
"""

from __future__ import annotations

import torch

from ..kinematics import expand_points, forward_kinematics, lbs_points, skinning_transforms
from ..rotations import rotation_6d_to_matrix


def _matrices(rotations: torch.Tensor) -> torch.Tensor:
    rotations = torch.as_tensor(rotations, dtype=torch.float32)
    if rotations.shape[-1] == 6 and rotations.shape[-2] != 3:
        return rotation_6d_to_matrix(rotations)
    if rotations.shape[-2:] != (3, 3):
        raise ValueError(f"rotations must be (T, N, 3, 3) or (T, N, 6), got {tuple(rotations.shape)}")
    return rotations


def joint_positions(character, rotations: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
    """Global joint positions of a clip on ``character``'s skeleton.

    Args:
        character: a :class:`meshret.Character`.
        rotations: (T, N, 3, 3) local rotations (or (T, N, 6)).
        root: (T, 3) root joint positions, cm.

    Returns:
        (T, N, 3) joint positions, cm.
    """
    sk = character.skeleton
    R = _matrices(rotations)
    _, pos = forward_kinematics(R, torch.as_tensor(root, dtype=torch.float32), sk.offsets, sk.parents)
    return pos


def pose_vertices(character, rotations: torch.Tensor, root: torch.Tensor, *, chunk: int = 256) -> torch.Tensor:
    """Skinned mesh vertices of a clip (linear blend skinning).

    Args:
        character: a :class:`meshret.Character`.
        rotations: (T, N, 3, 3) local rotations (or (T, N, 6)).
        root: (T, 3) root joint positions, cm.
        chunk: frames skinned per step.

    Returns:
        (T, V, 3) vertex positions, cm.
    """
    sk = character.skeleton
    R = _matrices(rotations)
    root = torch.as_tensor(root, dtype=torch.float32)
    expanded = expand_points(character.vertices, character.weights)  # (V, 4N), rest constant
    rest = sk.rest_positions
    out = []
    for s in range(0, R.shape[0], chunk):
        rot, pos = forward_kinematics(R[s:s + chunk], root[s:s + chunk], sk.offsets, sk.parents)
        A_R, A_t = skinning_transforms(rot, pos, rest)
        out.append(lbs_points(expanded, A_R, A_t))
    if not out:
        return character.vertices.new_zeros(0, character.num_vertices, 3)
    return torch.cat(out, dim=0)


def pose_motion(character, motion) -> torch.Tensor:
    """(T, V, 3) skinned vertices of a :class:`meshret.Motion` on ``character``."""
    return pose_vertices(character, motion.matrices(), motion.root)


def rest_pose(character, frames: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    """Identity rotations (T, N, 3, 3) and the rest root (T, 3): the character's T-pose as a clip."""
    n = character.skeleton.num_joints
    rot = torch.eye(3).expand(frames, n, 3, 3).clone()
    root = character.skeleton.offsets[0].expand(frames, 3).clone()
    return rot, root
