"""Test-time refinement of a retargeted clip for one exact (source, target) pair (``--refine N``).

Beyond the paper: starting from the network's output (or from Copy), N Adam steps on the target's
local rotations minimise

- ``dmi``: the DMI consistency with the source's field (the paper's cosine loss, on this pair),
- ``rec``: the distance to the source's rotations (a regulariser, small weight),
- ``ef``: the end effectors' global rotations,
- ``smooth``: the squared joint acceleration normalised by the target's height (no jitter),
- ``penetration``: arm points out of the target's torso, head and legs — the sensor-frame proxy of
  :mod:`meshret.losses.penetration` on the posed sensors and on a dense sample of posed vertices;
- ``contact``: appendix B's contact error as a loss — hand/body sensor pairs closer than the arm
  diameter in the source must not move apart (in units of each body's arm radius).

The root trajectory is kept (the explicit hip-height rule).
"""

from __future__ import annotations

import torch

from .kinematics import expand_points, expand_vectors, forward_kinematics, lbs_points, lbs_vectors, skinning_transforms
from .losses import DMIConsistencyLoss, global_rotations, penetration_penalty
from .losses.penetration import ARM_PARTS
from .rotations import matrix_to_6d, rotation_6d_to_matrix
from .sensors import pose_sensors
from .skeleton import CANONICAL_PARENTS, END_EFFECTORS, JOINT_INDEX

DEFAULT_WEIGHTS = {"dmi": 5.0, "rec": 0.05, "ef": 0.5, "smooth": 1000.0, "penetration": 20.0,
                   "vertex_penetration": 20.0, "contact": 2.0}


class _DenseBody:
    """A sample of the target's arm vertices and body vertices (with normals), folded for LBS."""

    def __init__(self, character, n_arm: int = 400, n_body: int = 2500):
        import trimesh

        parts = character.parts
        arm = (parts == ARM_PARTS[0]) | (parts == ARM_PARTS[1])
        w = character.weights
        attached = w[:, [JOINT_INDEX[n] for n in ("LeftShoulder", "RightShoulder", "Spine2")]].sum(1) > 0.3
        a_idx = (arm & ~attached).nonzero()[:, 0]
        a_idx = a_idx[:: max(1, len(a_idx) // n_arm)]
        b_idx = (~arm).nonzero()[:, 0]
        b_idx = b_idx[:: max(1, len(b_idx) // n_body)]
        normals = torch.tensor(trimesh.Trimesh(character.vertices.numpy(), character.faces.numpy(),
                                               process=False).vertex_normals.copy(), dtype=torch.float32)
        self.arm = expand_points(character.vertices[a_idx], w[a_idx])
        self.body = expand_points(character.vertices[b_idx], w[b_idx])
        self.body_n = expand_vectors(normals[b_idx], w[b_idx])
        self.rest = character.rest_joints
        self.offsets = character.skeleton.offsets

    def pose(self, R: torch.Tensor, root: torch.Tensor):
        """R (T, 22, 3, 3), root (T, 3) -> arm points (T, A, 3), body points and normals (T, N, 3)."""
        g_rot, g_pos = forward_kinematics(R, root, self.offsets, CANONICAL_PARENTS)
        A_R, A_t = skinning_transforms(g_rot, g_pos, self.rest)
        n = torch.nn.functional.normalize(lbs_vectors(self.body_n, A_R), dim=-1)
        return lbs_points(self.arm, A_R, A_t), lbs_points(self.body, A_R, A_t), n, g_pos


def contact_term(src_pts, tgt_pts, hands, body, valid, radius_src, radius_tgt) -> torch.Tensor:
    """mean relu(|d_B|/R_B - |d_A|/R_A)^2 over source contact pairs (|d_A| < 2 R_A); (T, S, 3) points."""
    d_a = torch.cdist(src_pts[:, hands], src_pts[:, body]) / radius_src
    d_b = torch.cdist(tgt_pts[:, hands], tgt_pts[:, body]) / radius_tgt
    ok = (d_a < 2.0) & valid[hands][:, None] & valid[body][None, :]
    if not ok.any():
        return d_b.sum() * 0.0
    return (torch.relu(d_b - d_a) ** 2)[ok].mean()


def _knots(T: int, spacing: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Linear interpolation from knots every ``spacing`` frames: (i0, i1, t) per frame, and the knot count."""
    n = max(2, -(-(T - 1) // spacing) + 1)
    pos = torch.arange(T, dtype=torch.float32) * (n - 1) / max(T - 1, 1)
    i0 = pos.floor().long().clamp(max=n - 2)
    return i0, i0 + 1, (pos - i0)[:, None, None], n


def refine_motion(source_motion, q_init, root, source, target, bank, field, steps: int = 100, lr: float = 0.005,
                  weights: dict | None = None, progress: bool = False, knot_spacing: int = 5, frames_per_step: int = 96,
                  seed: int = 0, smooth_passes: int = 3):
    """Refine (T, 22, 6) rotations for the target; returns (q, root).

    The correction is a smooth curve: a residual on the 6D rotations at knots every ``knot_spacing``
    frames, interpolated linearly, so refinement cannot add frame-to-frame jitter. Each step evaluates
    the losses on a random window of ``frames_per_step`` frames (all frames when the clip is shorter).
    """
    from tqdm.auto import tqdm

    w = {**DEFAULT_WEIGHTS, **(weights or {})}
    T = q_init.shape[0]
    coords, parts = bank.coords, bank.parts
    src, tgt = bank.select(torch.tensor([0])), bank.select(torch.tensor([1]))
    q_src = source_motion.rotations[None]
    with torch.no_grad():
        posed_src = pose_sensors(src["sensors"], src["sensor_weights"], rotation_6d_to_matrix(q_src),
                                 source_motion.root[None], src["offsets"], CANONICAL_PARENTS)
    dense = _DenseBody(target)
    ee = [JOINT_INDEX[n] for n in END_EFFECTORS]
    with torch.no_grad():
        glob_src = global_rotations(q_src, ee)
    dmi = DMIConsistencyLoss()
    h = float(target.height)
    R_arm = tgt["arm_radius"]
    arm = (parts == ARM_PARTS[0]) | (parts == ARM_PARTS[1])
    from .sensors.bones import BONE_INDEX

    hands = torch.isin(coords[:, 0].long(), torch.tensor([BONE_INDEX["LeftHand"], BONE_INDEX["RightHand"]]))
    both_valid = src["sensor_valid"][0] & tgt["sensor_valid"][0]
    i0, i1, tt, n_knots = _knots(T, knot_spacing)
    delta = torch.zeros(n_knots, 22, 6, requires_grad=True)
    opt = torch.optim.Adam([delta], lr=lr)
    gen = torch.Generator().manual_seed(seed)
    F = min(T, frames_per_step)
    bar = tqdm(range(steps), desc="meshret refine", disable=not progress)
    for _ in bar:
        s = int(torch.randint(0, T - F + 1, (1,), generator=gen)) if T > F else 0
        sl = slice(s, s + F)
        q = q_init[sl] + delta[i0[sl]] * (1 - tt[sl]) + delta[i1[sl]] * tt[sl]
        R = rotation_6d_to_matrix(q)[None]
        with torch.no_grad():
            sel = field.select(posed_src[:, sl], src["sensor_valid"], parts)
            field_src = field.compute(posed_src[:, sl], sel, src["sensor_valid"], tgt["sensor_valid"], coords,
                                      height=src["height"])
            if hasattr(field, "clean_source"):
                field_src = field.clean_source(field_src, posed_src[:, sl], src["arm_radius"])
        posed = pose_sensors(tgt["sensors"], tgt["sensor_weights"], R, root[None, sl], tgt["offsets"], CANONICAL_PARENTS)
        field_pred = field.compute(posed, sel, tgt["sensor_valid"], src["sensor_valid"], coords, height=tgt["height"])
        terms = {"dmi": dmi({"field_src": field_src, "field_pred": field_pred})}
        terms["rec"] = ((q - q_src[0, sl]) ** 2).mean()
        terms["ef"] = (global_rotations(q, ee) - glob_src[0, sl]).pow(2).sum((-1, -2)).mean()
        arm_pts, body_pts, body_n, joints = dense.pose(R[0], root[sl])
        if F >= 3:
            acc = joints[2:] - 2 * joints[1:-1] + joints[:-2]
            terms["smooth"] = (acc ** 2).sum(-1).mean() / h ** 2 * 900.0
        else:
            terms["smooth"] = torch.zeros(())
        sv = tgt["sensor_valid"][:, ~arm][:, None].expand(1, F, -1)
        pv = tgt["sensor_valid"][:, arm][:, None].expand(1, F, -1)
        terms["penetration"] = penetration_penalty(posed[:, :, arm, 0], posed[:, :, ~arm, 0], posed[:, :, ~arm, 1],
                                                   R_arm, sv, pv)
        terms["vertex_penetration"] = penetration_penalty(arm_pts[None], body_pts[None], body_n[None], R_arm)
        terms["contact"] = contact_term(posed_src[0, sl, :, 0], posed[0, :, :, 0], hands, ~arm, both_valid,
                                        src["arm_radius"][0], R_arm[0])
        loss = sum(w[k] * v for k, v in terms.items())
        opt.zero_grad()
        loss.backward()
        opt.step()
        if progress:
            bar.set_postfix({k: f"{float(v):.4f}" for k, v in terms.items()})
    with torch.no_grad():
        d = delta.detach()
        for _ in range(smooth_passes):  # low-pass the correction over the knots: windows meet without steps
            d = torch.cat([d[:1], 0.25 * d[:-2] + 0.5 * d[1:-1] + 0.25 * d[2:], d[-1:]]) if len(d) > 2 else d
        q_full = q_init + d[i0] * (1 - tt) + d[i1] * tt
        q_out = matrix_to_6d(rotation_6d_to_matrix(q_full))
    return q_out, root
