"""Jitter: mean joint acceleration magnitude, normalised by height; and its rotational, scale-free form.

``Jitter = mean_{t, j} ‖x_{t+1} − 2 x_t + x_{t−1}‖ · fps² / h``: the norm of the second finite
difference of the global joint positions (cm), times fps² (so cm/s²), divided by the character
height (cm); the unit is 1/s². Averaged over joints and the ``T − 2`` interior frames (clips
shorter than three frames contribute nothing). Constant-velocity motion gives 0.

Positional jitter depends on the body's proportions, not only on the motion: the same rotations
played on a body with longer limbs or a higher hip (Copy) have more of it. Mousey (hip height 35 cm,
a big head) to Mixamo's other characters: Copy has 1.45–2.05× the source's height-normalised
jitter on Angry and Gangnam Style with identical joint rotations. To compare a retargeted motion's
smoothness with the *source's* across bodies, :func:`rotation_jitter` measures the angular
acceleration of the joints' global rotations instead (rad/s²): ``ω_t = log(G_t G_{t−1}ᵀ) · fps``,
``mean_{t, j} ‖ω_{t+1} − ω_t‖ · fps``. Copy's global rotations are the source's, so Copy's rotation
jitter equals the source's exactly; whatever a retargeter adds shows as a ratio above 1.
"""

from __future__ import annotations

import torch



def joint_accelerations(positions: torch.Tensor, fps: float) -> torch.Tensor:
    """(*B, T, J, 3) joint positions, cm -> (*B, T − 2, J) acceleration magnitudes, cm/s²."""
    x = torch.as_tensor(positions, dtype=torch.float32)
    acc = x[..., 2:, :, :] - 2.0 * x[..., 1:-1, :, :] + x[..., :-2, :, :]
    return acc.norm(dim=-1) * float(fps) ** 2


def _per_clip(value, lead: tuple[int, ...]) -> torch.Tensor:
    v = torch.as_tensor(value, dtype=torch.float32)
    return v.reshape(v.shape + (1,) * (len(lead) + 2 - v.ndim)) if v.ndim else v


def jitter_values(positions: torch.Tensor, height, fps: float = 30.0) -> torch.Tensor:
    """(*B, T, J, 3) -> (*B, T − 2, J) acceleration magnitudes over height, 1/s² (``height``: number or (*B,))."""
    a = joint_accelerations(positions, fps)
    return a / _per_clip(height, tuple(a.shape[:-2])).to(a.device)


def jitter(positions: torch.Tensor, height, fps: float = 30.0) -> torch.Tensor:
    """Mean of :func:`jitter_values` (0 for clips shorter than three frames)."""
    v = jitter_values(positions, height, fps)
    return v.mean() if v.numel() else v.new_zeros(())


def rotation_jitter(global_rotations: torch.Tensor, fps: float = 30.0) -> torch.Tensor:
    """(*B, T, J, 3, 3) global joint rotations -> mean angular acceleration magnitude, rad/s² (see the module)."""
    from ..rotations import matrix_to_rotvec

    G = torch.as_tensor(global_rotations, dtype=torch.float32)
    if G.shape[-4] < 3:
        return G.new_zeros(())
    rel = G[..., 1:, :, :, :] @ G[..., :-1, :, :, :].transpose(-1, -2)  # world-frame step rotations
    omega = matrix_to_rotvec(rel) * float(fps)  # (*B, T-1, J, 3) rad/s
    return ((omega[..., 1:, :, :] - omega[..., :-1, :, :]).norm(dim=-1) * float(fps)).mean()
