"""Re-express a motion relative to a character's own bind pose when the clip's rest pose differs.

A BVH clip's rotations are relative to the BVH's rest pose (its OFFSETs); the character's mesh is bound
in its own rest pose. The shared Mixamo clips differ from their performers' meshes by up to a few
degrees per bone (straight vs slightly bent forearms). Applying the clip's rotations to the mesh as
they are would bend each bone by that difference. We correct each joint's global rotation by the
minimal rotation that takes the character's rest bone direction onto the clip's rest bone direction
(the joint's main child bone), so that posed bone directions match the clip's exactly.
"""

from __future__ import annotations

import torch

from ..kinematics import forward_kinematics
from ..motion import Motion
from ..rotations import shortest_arc_rotation
from ..skeleton import CANONICAL_PARENTS, children_of

#: child whose bone defines a joint's direction where a joint has several children
MAIN_CHILD = {0: 1, 3: 4}


def align_rotations(rotations: torch.Tensor, clip_offsets: torch.Tensor, char_offsets: torch.Tensor) -> torch.Tensor:
    """(T, 22, 3, 3) local rotations for ``char_offsets`` that reproduce the clip's bone directions."""
    kids = children_of(CANONICAL_PARENTS)
    N = len(CANONICAL_PARENTS)
    A = torch.eye(3).repeat(N, 1, 1)  # per joint: character rest bone -> clip rest bone
    for j in range(N):
        if not kids[j]:
            continue
        c = MAIN_CHILD.get(j, kids[j][0])
        A[j] = shortest_arc_rotation(char_offsets[c][None], clip_offsets[c][None])[0]
    glob, _ = forward_kinematics(rotations, torch.zeros(rotations.shape[0], 3), clip_offsets, CANONICAL_PARENTS)
    new_glob = glob @ A
    local = new_glob.clone()
    for j, p in enumerate(CANONICAL_PARENTS):
        if p >= 0:
            local[:, j] = new_glob[:, p].mT @ new_glob[:, j]
    return local


def align_to_character(motion: Motion, character) -> Motion:
    """The motion with rotations relative to ``character``'s rest pose (unchanged if the rests agree)."""
    skel = getattr(motion, "skeleton", None)
    if skel is None:
        return motion
    clip_off, char_off = skel.offsets, character.skeleton.offsets
    dirs = lambda o: torch.nn.functional.normalize(o[1:], dim=-1)  # noqa: E731
    if (dirs(clip_off) - dirs(char_off)).abs().max() < 1e-4:
        return motion
    rot = align_rotations(motion.matrices(), clip_off, char_off)
    out = Motion(motion.root, rot, motion.fps, list(motion.joint_names), motion.name, motion.source)
    out.skeleton, out.rig, out.joint_map = character.skeleton, getattr(motion, "rig", None), getattr(motion, "joint_map", None)
    return out
