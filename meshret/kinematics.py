"""Forward kinematics and linear blend skinning, batched, differentiable, float32.

Shapes use ``*B`` for any batch dimensions (for example ``(B, T)``), ``N`` joints, ``V`` points.
Units are centimetres. Skinning folds the weights into one matrix multiply: the rest points are
expanded once into a ``(V, 4N)`` matrix ``[w_n · (x, 1)]`` (rest constant, precomputable), and every
frame is then a single ``(V, 4N) @ (4N, 3)`` product with the stacked skinning matrices; no
per-vertex blended matrix is ever formed (the design notes measured this 14x faster).
"""

from __future__ import annotations

import torch


def forward_kinematics(rotations: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor, parents):
    """Global joint rotations and positions.

    Args:
        rotations: (*B, N, 3, 3) local rotation matrices (world-aligned rest frame).
        root: (*B, 3) root joint position, cm.
        offsets: (N, 3) or (*B, N, 3) rest offsets from each joint's parent, cm.
        parents: N parent indices (-1 for the root), parents first.

    Returns:
        global_rot: (*B, N, 3, 3) and global_pos: (*B, N, 3).
    """
    rots, poss = [], []
    for j, p in enumerate(parents):
        if p < 0:
            rots.append(rotations[..., j, :, :])
            poss.append(root)
        else:
            rots.append(rots[p] @ rotations[..., j, :, :])
            poss.append(poss[p] + (rots[p] @ offsets[..., j, :, None])[..., 0])
    return torch.stack(rots, dim=-3), torch.stack(poss, dim=-2)


def skinning_transforms(global_rot: torch.Tensor, global_pos: torch.Tensor, rest_positions: torch.Tensor):
    """Skinning matrices ``A_n = G_n · G_n(rest)⁻¹`` as rotation and translation.

    Args:
        global_rot: (*B, N, 3, 3); global_pos: (*B, N, 3); rest_positions: (N, 3) or (*B, N, 3).

    Returns:
        (*B, N, 3, 3) rotations and (*B, N, 3) translations: ``x' = A_R x + A_t``.
    """
    trans = global_pos - (global_rot @ rest_positions[..., None])[..., 0]
    return global_rot, trans


def expand_points(points: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Fold skin weights into the rest points: (V, 3), (V, N) -> (V, 4N) = [w_n · (x, 1)]."""
    homo = torch.cat([points, torch.ones_like(points[..., :1])], dim=-1)  # (V, 4)
    return (weights[..., :, None] * homo[..., None, :]).flatten(-2)


def expand_vectors(vectors: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Fold skin weights into rest vectors (no translation): (V, 3), (V, N) -> (V, 3N)."""
    return (weights[..., :, None] * vectors[..., None, :]).flatten(-2)


def _stack_affine(rot: torch.Tensor, trans: torch.Tensor) -> torch.Tensor:
    """(*B, N, 3, 3), (*B, N, 3) -> (*B, 4N, 3): row block n is [A_Rᵀ; A_tᵀ]."""
    m = torch.cat([rot.transpose(-1, -2), trans[..., None, :]], dim=-2)  # (*B, N, 4, 3)
    return m.flatten(-3, -2)


def lbs_points(expanded: torch.Tensor, rot: torch.Tensor, trans: torch.Tensor) -> torch.Tensor:
    """Skin points: (V, 4N) expanded rest points and skinning transforms (*B, N, ...) -> (*B, V, 3)."""
    return expanded @ _stack_affine(rot, trans)


def lbs_vectors(expanded: torch.Tensor, rot: torch.Tensor) -> torch.Tensor:
    """Skin direction vectors: (V, 3N) expanded rest vectors and (*B, N, 3, 3) -> (*B, V, 3) (not renormalised)."""
    return expanded @ rot.transpose(-1, -2).flatten(-3, -2)


def skin(points: torch.Tensor, weights: torch.Tensor, rot: torch.Tensor, trans: torch.Tensor) -> torch.Tensor:
    """One-call LBS of (V, 3) points with (V, N) weights; see :func:`lbs_points`."""
    return lbs_points(expand_points(points, weights), rot, trans)


def orthonormalize_frames(frames: torch.Tensor) -> torch.Tensor:
    """Re-orthonormalise (…, 3, 3) frames stored as rows [normal, tangent, bitangent], right handed.

    The normal is kept in direction, the tangent is made perpendicular to it, and the bitangent is
    ``normal × tangent``. Differentiable.
    """
    n = torch.nn.functional.normalize(frames[..., 0, :], dim=-1, eps=1e-8)
    t = frames[..., 1, :]
    t = torch.nn.functional.normalize(t - (t * n).sum(-1, keepdim=True) * n, dim=-1, eps=1e-8)
    b = torch.linalg.cross(n, t, dim=-1)
    return torch.stack([n, t, b], dim=-2)
