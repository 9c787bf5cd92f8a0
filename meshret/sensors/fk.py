"""Sensor forward kinematics (paper §3.3): LBS of sensor points and tangent frames.

``s_i^t = Σ_n ω(p_i)_n G_n(Q^t) · s_i``: the point is skinned with the full transforms, the frame
rows (normal, tangent, bitangent) with their rotation parts only, then re-orthonormalised
(:func:`meshret.kinematics.orthonormalize_frames`: the normal keeps its direction). Weights are folded
into one matrix multiply per batch (:func:`~meshret.kinematics.expand_points`,
:func:`~meshret.kinematics.expand_vectors`); there is no per-sensor Python loop. Invalid sensors
(zero weights) stay at zero. Differentiable with respect to rotations, root and offsets.
"""

from __future__ import annotations

import torch

from ..kinematics import expand_points, expand_vectors, forward_kinematics, orthonormalize_frames, skinning_transforms


def rest_positions_from_offsets(offsets: torch.Tensor, parents) -> torch.Tensor:
    """(*B, N, 3) offsets (``offsets[..., 0, :]`` = rest root position) -> (*B, N, 3) rest joint positions."""
    pos = []
    for j, p in enumerate(parents):
        pos.append(offsets[..., j, :] if p < 0 else pos[p] + offsets[..., j, :])
    return torch.stack(pos, dim=-2)


def pose_sensors(sensors: torch.Tensor, weights: torch.Tensor, rotations: torch.Tensor, root: torch.Tensor,
                 offsets: torch.Tensor, parents, frames: bool = True, global_transforms=None) -> torch.Tensor:
    """Posed sensors for every frame.

    Args:
        sensors: (S, 4, 3) or (B, S, 4, 3) rest sensors ``[point; normal; tangent; bitangent]``
            (:meth:`SensorSet.as_tensor`), cm.
        weights: (S, N) or (B, S, N) sensor skin weights (zero rows for invalid sensors).
        rotations: (B, T, N, 3, 3) local joint rotations (world-aligned rest frame; identity = rest).
        root: (B, T, 3) root joint positions, cm.
        offsets: (N, 3) or (B, N, 3) rest offsets (``offsets[0]`` = rest root position).
        parents: N parent indices.
        frames: False: the points only (the frame rows are neither skinned nor re-orthonormalised;
            about half the work, for callers that read positions: the push-out's arm samples).
        global_transforms: ``forward_kinematics(rotations, root, offsets[:, None], parents)`` when the
            caller has it already (it needs the joints too), or None: computed here.

    Returns:
        (B, T, S, 4, 3) posed sensors (frames orthonormal, rows [n, t, b]); (B, T, S, 1, 3), the
        points, with ``frames=False`` (the same values as row 0 of the full result).
    """
    if rotations.ndim != 5:
        raise ValueError(f"pose_sensors: rotations must be (B, T, N, 3, 3), got {tuple(rotations.shape)}")
    B, T, N = rotations.shape[:3]
    if sensors.ndim == 3:
        sensors = sensors.expand(B, *sensors.shape)
    if weights.ndim == 2:
        weights = weights.expand(B, *weights.shape)
    S = sensors.shape[1]
    dtype = rotations.dtype
    sensors, weights = sensors.to(dtype), weights.to(dtype)
    off_b = offsets if offsets.ndim == 3 else offsets.expand(B, *offsets.shape)
    rest = rest_positions_from_offsets(off_b, parents)  # (B, N, 3)
    grot, gpos = global_transforms if global_transforms is not None else \
        forward_kinematics(rotations, root, off_b[:, None], parents)  # (B, T, N, 3, 3), (B, T, N, 3)
    rot, trans = skinning_transforms(grot, gpos, rest[:, None])
    pts = expand_points(sensors[:, :, 0], weights)  # (B, S, 4N)
    rows = sensors[:, :, 1:].reshape(B, S * 3, 3)
    vec = expand_vectors(rows, weights.repeat_interleave(3, dim=1))  # (B, 3S, 3N)
    # The products of kinematics.lbs_points / lbs_vectors with the frames folded into the columns:
    # (B, S, 4N) @ (B, 4N, T·3) is one bmm per clip; broadcasting (B, 1, S, 4N) @ (B, T, 4N, 3) would
    # first copy the expanded sensors T times (measured 2.3x slower for 32 clips × 30 frames).
    affine = torch.cat([rot.transpose(-1, -2), trans[..., None, :]], dim=-2).flatten(-3, -2)  # (B, T, 4N, 3)
    p = pts @ affine.permute(0, 2, 1, 3).reshape(B, 4 * N, T * 3)  # (B, S, T·3)
    p = p.reshape(B, S, T, 3).transpose(1, 2)
    if not frames:
        return p[..., None, :]
    linear = rot.transpose(-1, -2).flatten(-3, -2)  # (B, T, 3N, 3)
    f = vec @ linear.permute(0, 2, 1, 3).reshape(B, 3 * N, T * 3)  # (B, 3S, T·3)
    f = orthonormalize_frames(f.reshape(B, S, 3, T, 3).permute(0, 3, 1, 2, 4))
    return torch.cat([p[..., None, :], f], dim=-2)
