"""New body shapes from real characters: the rest mesh thickened or thinned about its bones, skeleton kept.

The network fails on bodies unlike its training ones (a belly deeper than any seen, a slim torso): the
ten Mixamo characters and 24 procedural bodies are few shapes. Here a character's rest mesh is scaled
about each bone's segment (a vertex's offset from the nearest point of the segment scaled, blended over
the vertex's skin weights, so seams between bones stay smooth), with the torso's depth (along the
character's facing) and width scaled apart. The skeleton, skin weights and faces are kept, so every clip
of the original plays on the new body unchanged; only the surface the arms meet moves.

Hand-written rather than a library's: it is a few lines of tensor algebra over the skin weights and the
bone segments, and no mesh library offers a skinning-aware radial scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..character import Character
from ..skeleton import JOINT_INDEX, children_of

#: The torso joints whose segments take the torso's depth and width factors: the belly (hips to Spine1)
#: and the chest (Spine2).
BELLY_JOINTS: tuple[str, ...] = ("Hips", "Spine", "Spine1")
CHEST_JOINTS: tuple[str, ...] = ("Spine2",)
ARM_JOINTS: tuple[str, ...] = ("LeftArm", "LeftForeArm", "RightArm", "RightForeArm")
LEG_JOINTS: tuple[str, ...] = ("LeftUpLeg", "LeftLeg", "RightUpLeg", "RightLeg")


@dataclass(frozen=True)
class GirthScales:
    """Radial scale factors (1 = unchanged) of one reshaped body (not a procedural
    :class:`meshret.procedural.shapes.BodyShape`, which describes a body to generate).

    Attributes:
        belly_depth, belly_width: the belly's (hips, spine, spine1) extent along the facing and across it.
        chest_depth, chest_width: the chest's (spine2).
        arms: the upper arms' and forearms' thickness (hands kept).
        legs: the thighs' and shins' thickness (feet kept).
    """

    belly_depth: float = 1.0
    belly_width: float = 1.0
    chest_depth: float = 1.0
    chest_width: float = 1.0
    arms: float = 1.0
    legs: float = 1.0


def bone_segments(rest_joints: torch.Tensor, parents) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, 3) start and (N, 3) end of each joint's bone segment, cm: joint -> its first child; a leaf's
    runs on from the joint by half its parent's bone (the hand's palm, the head, the toe)."""
    kids = children_of(parents)
    start = rest_joints.clone()
    end = rest_joints.clone()
    for j, ks in enumerate(kids):
        if ks:
            end[j] = rest_joints[ks[0]]
        elif parents[j] >= 0:
            end[j] = rest_joints[j] + 0.5 * (rest_joints[j] - rest_joints[parents[j]])
    return start, end


def closest_on_segments(points: torch.Tensor, start: torch.Tensor, end: torch.Tensor) -> torch.Tensor:
    """(V, N, 3) the closest point to each of (V, 3) points on each of N segments (start, end (N, 3))."""
    d = end - start                                                       # (N, 3)
    t = ((points[:, None] - start[None]) * d[None]).sum(-1) / (d * d).sum(-1).clamp(min=1e-8)[None]
    return start[None] + t.clamp(0.0, 1.0)[..., None] * d[None]


def joint_scale_matrices(shape: GirthScales, forward: torch.Tensor, num_joints: int) -> torch.Tensor:
    """(N, 3, 3) the linear map applied to a vertex's offset from each joint's segment: identity but on
    the torso (depth along ``forward``'s horizontal part, width across it, height kept), the arms and
    the legs (uniform)."""
    up = torch.tensor([0.0, 1.0, 0.0])
    f = forward.float().clone()
    f[1] = 0.0
    f = torch.nn.functional.normalize(f if f.norm() > 1e-6 else torch.tensor([0.0, 0.0, 1.0]), dim=0)
    w = torch.linalg.cross(up, f)
    eye = torch.eye(3)
    out = eye.repeat(num_joints, 1, 1)

    def torso(depth: float, width: float) -> torch.Tensor:
        return eye + (depth - 1.0) * torch.outer(f, f) + (width - 1.0) * torch.outer(w, w)

    for name in BELLY_JOINTS:
        out[JOINT_INDEX[name]] = torso(shape.belly_depth, shape.belly_width)
    for name in CHEST_JOINTS:
        out[JOINT_INDEX[name]] = torso(shape.chest_depth, shape.chest_width)
    for name in ARM_JOINTS:
        out[JOINT_INDEX[name]] = shape.arms * eye
    for name in LEG_JOINTS:
        out[JOINT_INDEX[name]] = shape.legs * eye
    return out


def reshape_vertices(vertices: torch.Tensor, weights: torch.Tensor, rest_joints: torch.Tensor, parents,
                     scales: torch.Tensor) -> torch.Tensor:
    """(V, 3) rest vertices moved by ``v + sum_j w_j (S_j - I)(v - c_j(v))``, cm.

    Args:
        vertices: (V, 3) rest vertices, cm. weights: (V, N) skin weights (rows sum to 1).
        rest_joints: (N, 3) rest joint positions, cm. parents: N parent indices.
        scales: (N, 3, 3) per-joint maps ``S_j`` of the offset from the joint's segment (``c_j(v)`` is
            the closest point of it); identity rows leave their vertices where they are.
    """
    start, end = bone_segments(rest_joints, parents)
    moved = (scales - torch.eye(3)).abs().sum(dim=(1, 2)) > 0             # only the joints that change
    out = vertices.clone()
    if not moved.any():
        return out
    idx = torch.nonzero(moved).flatten()
    for chunk in torch.split(torch.arange(vertices.shape[0]), 8192):
        v = vertices[chunk]
        c = closest_on_segments(v, start[idx], end[idx])                  # (v, m, 3)
        delta = torch.einsum("mab,vmb->vma", scales[idx] - torch.eye(3), v[:, None] - c)
        out[chunk] = v + (weights[chunk][:, idx, None] * delta).sum(1)
    return out


def reshape_character(character: Character, shape: GirthScales, name: str) -> Character:
    """A new :class:`Character` named ``name``: ``character``'s rest mesh reshaped by ``shape``, its
    skeleton, faces, skin weights, parts and facing kept (height and arm radius measured anew)."""
    v = reshape_vertices(character.vertices, character.weights, character.rest_joints, character.skeleton.parents,
                         joint_scale_matrices(shape, character.forward, character.skeleton.num_joints))
    return Character(name, v, character.faces, character.skeleton, character.weights, character.parts,
                     character.forward, source=f"{character.source or character.name} reshaped {shape}")


def draw_shapes(n: int, seed: int, belly_depth=(0.9, 1.6), belly_width=(0.9, 1.25), chest_depth=(0.9, 1.35),
                chest_width=(0.9, 1.2), arms=(0.85, 1.3), legs=(0.9, 1.2)) -> list[GirthScales]:
    """``n`` sets of factors drawn uniformly (seeded) within the ranges, but the chest's depth: the mean of
    its own uniform draw and ``1 + 0.6 (belly depth - 1)``, clipped to its range (a deep belly under a flat
    chest is rarer than the two together)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        bd = float(rng.uniform(*belly_depth))
        cd = float(np.clip(0.5 * float(rng.uniform(*chest_depth)) + 0.5 * (1.0 + (bd - 1.0) * 0.6), *chest_depth))
        out.append(GirthScales(belly_depth=bd, belly_width=float(rng.uniform(*belly_width)), chest_depth=cd,
                             chest_width=float(rng.uniform(*chest_width)), arms=float(rng.uniform(*arms)),
                             legs=float(rng.uniform(*legs))))
    return out
