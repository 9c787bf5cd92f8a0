"""The loss terms of test-time refinement (:mod:`meshret.refine`) for one exact (source, target) pair:
what is computed once per pair (:class:`RefinePair`: contact sensors, the body's signed-distance grid,
the source's hand and torso goals) and each step's differentiable terms and summary figures.

Rotations are (T, 22, 6) continuous-6D, positions cm, Y up; distances in the contact terms are in
arm radii.
"""

from __future__ import annotations

import torch

from ..kinematics import expand_points, forward_kinematics, lbs_points, skinning_transforms
from ..losses import DMIConsistencyLoss, global_rotations
from ..metrics.contact import kept_contacts_per_frame
from ..metrics.posture import TORSO_JOINTS, hand_direction_cosine_per_frame, hand_vectors, torso_deviation
from ..rotations import rotation_6d_to_matrix
from ..sensors import pose_sensors
from ..skeleton import ARM_PARTS, CANONICAL_PARENTS, END_EFFECTORS, JOINT_INDEX

_CHEST = JOINT_INDEX["Spine2"]
_HANDS = (JOINT_INDEX["LeftHand"], JOINT_INDEX["RightHand"])



def _arm_candidates(target, attached_max: float) -> torch.Tensor:
    """(V,) bool: arm vertices bound less than ``attached_max`` to the shoulders and chest."""
    parts, w = target.parts, target.weights
    arm = (parts == ARM_PARTS[0]) | (parts == ARM_PARTS[1])
    attached = w[:, [JOINT_INDEX[n] for n in ("LeftShoulder", "RightShoulder", "Spine2")]].sum(1) > attached_max
    return arm & ~attached


def arm_sample(target, n_arm: int) -> torch.Tensor:
    """(A,) indices of up to ``n_arm`` arm vertices, spread evenly over the mesh's order, those bound to
    the shoulders/chest left out (they sit on the shoulder cut, where no rotation of the arm moves them out)."""
    idx = _arm_candidates(target, 0.3).nonzero()[:, 0]
    return idx[:: max(1, len(idx) // n_arm)]


def focus_sample(target, sdf, R: torch.Tensor, root: torch.Tensor, n_focus: int, every: int = 4) -> torch.Tensor:
    """(F,) indices of up to ``n_focus`` arm vertices that the motion ``R`` (T, 22, 3, 3), ``root`` (T, 3)
    puts inside the body on the most frames (every ``every``-th frame, the fast query), most often first.

    Penetration concentrates on few vertices: on Hip Hop → AJ after refinement, 5 % of the arm's
    vertices (the armpit's, bound 60-100 % to the upper arm) held 90 % of the inside vertex-frames, and
    an even sample of 229 of the 934 held 14 %. Vertices bound up to half to the chest count here.
    """
    idx = _arm_candidates(target, 0.5).nonzero()[:, 0]
    if n_focus <= 0 or len(idx) == 0:
        return idx[:0]
    with torch.no_grad():
        g_rot, g_pos = forward_kinematics(R[::every], root[::every], target.skeleton.offsets, CANONICAL_PARENTS)
        A_R, A_t = skinning_transforms(g_rot, g_pos, target.rest_joints)
        pts = expand_points(target.vertices[idx], target.weights[idx])
        count = (sdf.query(lbs_points(pts, A_R, A_t), A_R, A_t) < 0).sum(0)
    order = count.argsort(descending=True)[:n_focus]
    return idx[order[count[order] > 0]]


class RefinePair:
    """Everything refinement needs of one (source, target) pair, computed once (no gradient); ``opts`` is
    the run's :class:`~meshret.refine.loop.RefineOptions`."""

    def __init__(self, source_motion, root, source, target, opts):
        from ..body_sdf import body_sdf
        from ..bank import CharacterBank
        from ..sensors.bones import BONE_INDEX

        self.target, self.root, self.opts = target, root, opts
        q_src = source_motion.rotations
        self.q_src = q_src
        R_src = rotation_6d_to_matrix(q_src)
        cbank = CharacterBank.from_characters([source, target], opts.contact_layout)
        self.c_src, self.c_tgt = cbank.select(torch.tensor([0])), cbank.select(torch.tensor([1]))
        self.c_body = ~((cbank.parts == ARM_PARTS[0]) | (cbank.parts == ARM_PARTS[1]))
        self.hands = torch.isin(cbank.coords[:, 0].long(),
                                torch.tensor([BONE_INDEX["LeftHand"], BONE_INDEX["RightHand"]]))
        self.both_valid = self.c_src["sensor_valid"][0] & self.c_tgt["sensor_valid"][0]
        self.hand_idx, self.body_idx = self.hands.nonzero()[:, 0], self.c_body.nonzero()[:, 0]
        self.r_src, self.r_tgt = float(self.c_src["arm_radius"][0]), float(self.c_tgt["arm_radius"][0])
        with torch.no_grad():
            self.src_sensors = pose_sensors(self.c_src["sensors"], self.c_src["sensor_weights"], R_src[None],
                                            source_motion.root[None], self.c_src["offsets"], CANONICAL_PARENTS)[0]
            g_src, self.j_src = forward_kinematics(R_src, source_motion.root, source.skeleton.offsets,
                                                   CANONICAL_PARENTS)
        self.sdf = body_sdf(target, opts.sdf_voxel)
        self.arm_index = arm_sample(target, opts.n_arm)
        self.arm = expand_points(target.vertices[self.arm_index], target.weights[self.arm_index])
        self.arm_even = self.arm  #: the even sample: the summary's figure (the pushed sample may be focused)
        self.even_index = self.arm_index  #: the even sample's vertex indices
        self.even = torch.ones(len(self.arm_index), dtype=torch.bool)  #: which pushed samples are the even ones
        self.sample_weight = torch.ones(len(self.arm_index))  #: each pushed sample's share of the arm (mean 1)
        self.offsets, self.rest = target.skeleton.offsets, target.rest_joints
        self.h = float(target.height)
        # goals: the source's hand vectors, its hands in its chest frame (scaled), Copy's torso
        self.hv_src = hand_vectors(self.j_src)
        arm_len = lambda ch: float(sum(ch.skeleton.offsets[JOINT_INDEX[n]].norm()  # noqa: E731
                                       for n in ("LeftArm", "LeftForeArm", "LeftHand")))
        scale = arm_len(target) / max(arm_len(source), 1e-6)
        chest = g_src[:, _CHEST]
        rel = self.j_src[:, list(_HANDS)] - self.j_src[:, None, _CHEST]
        self.hand_local = torch.einsum("tba,thb->tha", chest, rel) * scale  # (T, 2, 3) in the chest frame
        with torch.no_grad():
            g_copy, j_copy = forward_kinematics(R_src, root, self.offsets, CANONICAL_PARENTS)
            #: (T,) Copy's hand-direction cosine per frame: the floor ``hand_keep`` holds
            self.cos_copy = hand_direction_cosine_per_frame(self.j_src, j_copy)
        self.torso_idx = [JOINT_INDEX[n] for n in TORSO_JOINTS]
        self.g_copy = g_copy
        self.ee = [JOINT_INDEX[n] for n in END_EFFECTORS]
        with torch.no_grad():
            self.glob_src_ee = global_rotations(q_src, self.ee)

    def focus(self, q: torch.Tensor) -> None:
        """Add to the pushed arm sample the ``n_focus`` vertices the (T, 22, 6) motion ``q`` puts inside the
        body most often (:func:`focus_sample`); called again, it adds those of the new motion (the
        sample only grows)."""
        extra = focus_sample(self.target, self.sdf, rotation_6d_to_matrix(q), self.root, self.opts.n_focus)
        index = torch.unique(torch.cat([self.arm_index, extra]))
        if len(index) > len(self.arm_index):
            self.even = torch.isin(index, self.even_index)
            # stratified: an even sample stands for the arm vertices between it and the next, a focused
            # one for itself, so the push-out's mean estimates the whole arm's (the metric's) penetration
            per_even = int(_arm_candidates(self.target, 0.3).sum()) / max(int(self.even.sum()), 1)
            w = torch.where(self.even, torch.tensor(per_even), torch.tensor(1.0))
            self.sample_weight = w / w.mean()
            self.arm_index = index
            self.arm = expand_points(self.target.vertices[index], self.target.weights[index])

    def contact_sensors(self, R: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
        """(T, 22, 3, 3) rotations, (T, 3) root -> (T, S, 3) the target's contact sensors, posed."""
        return pose_sensors(self.c_tgt["sensors"], self.c_tgt["sensor_weights"], R[None], root[None],
                            self.c_tgt["offsets"], CANONICAL_PARENTS)[0, :, :, 0]

    def terms(self, q: torch.Tensor, q_start: torch.Tensor, rec_weight: torch.Tensor, w: dict,
              frames: torch.Tensor | None = None) -> dict:
        """(F, 22, 6) rotations of the clip's ``frames`` (all when None) -> the loss terms (differentiable)."""
        o = self.opts
        fr = slice(None) if frames is None else frames
        root, src_sensors = self.root[fr], self.src_sensors[fr]
        R = rotation_6d_to_matrix(q)
        g_rot, g_pos = forward_kinematics(R, root, self.offsets, CANONICAL_PARENTS)
        t = {"rec": (((q - q_start[fr]) ** 2) * rec_weight).mean(),
             "ef": (global_rotations(q, self.ee) - self.glob_src_ee[fr]).pow(2).sum((-1, -2)).mean()}
        if q.shape[0] >= 3:
            acc = g_pos[2:] - 2 * g_pos[1:-1] + g_pos[:-2]
            gap = 1 if frames is None or len(frames) < 2 else int(frames[1] - frames[0])
            t["smooth"] = (acc ** 2).sum(-1).mean() / self.h ** 2 * 900.0 / gap ** 4  # per frame²
        cos = torch.nn.functional.cosine_similarity(hand_vectors(g_pos), self.hv_src[fr], dim=-1, eps=1e-6)
        t["hand_dir"] = (1.0 - cos).mean()
        # × 1e4: a frame 0.01 below its floor costs 1 before the weight
        t["hand_keep"] = torch.relu(self.cos_copy[fr] - o.hand_keep_margin - cos.mean(-1)).pow(2).mean() * 1e4
        # a figure (no weight): how far the frames' mean cosine is below Copy's, less the free margin
        t["hand_cos_deficit"] = (self.cos_copy[fr].mean() - o.hand_keep_margin - cos.mean()).detach()
        goal = g_pos[:, None, _CHEST] + torch.einsum("tab,thb->tha", g_rot[:, _CHEST], self.hand_local[fr])
        off = (g_pos[:, list(_HANDS)] - goal).norm(dim=-1) / self.h
        t["hand_torso"] = torch.relu(off - o.hand_slack).pow(2).mean()
        tr = (g_rot[:, self.torso_idx] * self.g_copy[fr][:, self.torso_idx]).sum((-1, -2))
        cos_t = (tr - 1.0) / 2.0
        free = 1.0 - torch.cos(torch.deg2rad(torch.tensor(o.torso_free_deg)))
        t["torso"] = (torch.relu((1.0 - cos_t) - free) / free).pow(2).mean()
        if w.get("contact", 0.0) > 0:
            c_posed = self.contact_sensors(R, root)
            t["contact"] = contact_term(src_sensors[:, :, 0], c_posed, self.hands, self.c_body, self.both_valid,
                                        self.r_src, self.r_tgt, o.contact_slack, src_sensors[:, :, 1], o.contact_huber)
        if w.get("inside", 0.0) > 0:
            A_R, A_t = skinning_transforms(g_rot, g_pos, self.rest)
            x = lbs_points(self.arm, A_R, A_t)
            s = self.sdf.query(x, A_R.detach(), A_t.detach())  # the body is the fixed reference
            d = torch.relu(o.margin - s) / self.r_tgt
            eps = 0.05  # pseudo-Huber: a shallow vertex pushed as firmly as a deep one (the metric counts)
            t["inside"] = (((d ** 2 + eps ** 2).sqrt() - eps) * (d > 0) * self.sample_weight).mean()
            # a figure, not a term (no weight): the arm's inside share, estimated from the stratified sample
            t["inside_share"] = ((s < 0).float() * self.sample_weight).mean().detach()
        return t

    def figures(self, q: torch.Tensor) -> dict:
        """The summary's figures of (T, 22, 6) rotations (no gradient)."""
        from ..metrics.jitter import jitter, rotation_jitter

        with torch.no_grad():
            R = rotation_6d_to_matrix(q)
            g_rot, g_pos = forward_kinematics(R, self.root, self.offsets, CANONICAL_PARENTS)
            A_R, A_t = skinning_transforms(g_rot[::2], g_pos[::2], self.rest)
            inside = self.sdf.inside(lbs_points(self.arm_even, A_R, A_t), A_R, A_t)
            kept, pairs = kept_contacts_per_frame(self.src_sensors[:, :, 0], self.contact_sensors(R, self.root), self.hand_idx,
                                                  self.body_idx, self.c_src["sensor_valid"][0],
                                                  self.c_tgt["sensor_valid"][0], self.r_src, self.r_tgt)
            dev = torso_deviation(g_rot, self.g_copy)
            return {"penetration": float(inside.float().mean()),
                    "kept": float(kept.sum() / pairs.sum()) if int(pairs.sum()) else 1.0,
                    "hand_cosine": float(hand_direction_cosine_per_frame(self.j_src, g_pos).mean()),
                    "torso_max": float(dev.max()), "torso_mean": float(dev.mean()),
                    "rot_jitter": float(rotation_jitter(g_rot)), "jitter": float(jitter(g_pos[None], self.h))}


def dmi_term(source_motion, bank, field_):
    """The optional DMI consistency term over the whole clip (the model's layout): a closure ``(q, root) -> loss``."""
    src, tgt = bank.select(torch.tensor([0])), bank.select(torch.tensor([1]))
    coords, parts = bank.coords, bank.parts
    dmi = DMIConsistencyLoss()
    with torch.no_grad():
        posed_src = pose_sensors(src["sensors"], src["sensor_weights"], rotation_6d_to_matrix(source_motion.rotations)[None],
                                 source_motion.root[None], src["offsets"], CANONICAL_PARENTS)
        sel = field_.select(posed_src, src["sensor_valid"], parts)
        field_src = field_.compute(posed_src, sel, src["sensor_valid"], tgt["sensor_valid"], coords, height=src["height"])
        if hasattr(field_, "clean_source"):
            field_src = field_.clean_source(field_src, posed_src, src["arm_radius"])

    def term(q, root):
        posed = pose_sensors(tgt["sensors"], tgt["sensor_weights"], rotation_6d_to_matrix(q)[None], root[None],
                             tgt["offsets"], CANONICAL_PARENTS)
        pred = field_.compute(posed, sel, tgt["sensor_valid"], src["sensor_valid"], coords, height=tgt["height"])
        return dmi({"field_src": field_src, "field_pred": pred})
    return term


def contact_term(src_pts, tgt_pts, hands, body, valid, radius_src, radius_tgt, slack: float = 0.0,
                 src_normals=None, huber: float | None = None) -> torch.Tensor:
    """mean relu(|d_B|/R_B - |d_A|/R_A - slack)^2 over source contact pairs (|d_A| < 2 R_A); (T, S, 3) points.

    ``src_normals`` (T, S, 3): the source's sensor normals. Where given, a source hand sensor behind a
    body sensor's surface (``n · (p_hand − p_body) < 0``) counts at its *clean* distance: the
    normal component dropped, as the clean DMI field does (:mod:`meshret.fields.clean`). A hand
    buried in its own body is close to every body sensor around it; holding all those raw
    distances would hold the target's hand inside, while the clean ones are what a hand on the
    surface there has. ``slack`` (arm radii) lets a pair drift apart that much for free (the
    kept-contact measure allows 0.5, :func:`~meshret.metrics.contact.kept_contact_share`).
    """
    rel = src_pts[:, hands, None, :] - src_pts[:, None, body, :]  # (T, H, B, 3)
    contact = rel.norm(dim=-1) / radius_src < 2.0
    if src_normals is not None:
        n = src_normals[:, None, body, :]
        rel = rel - torch.clamp((rel * n).sum(-1, keepdim=True), max=0.0) * n
    d_a = rel.norm(dim=-1) / radius_src
    d_b = torch.cdist(tgt_pts[:, hands], tgt_pts[:, body]) / radius_tgt
    ok = contact & valid[hands][:, None] & valid[body][None, :]
    if not ok.any():
        return d_b.sum() * 0.0
    x = torch.relu(d_b - d_a - slack)[ok]
    if huber is None:
        return (x ** 2).mean()
    # Huber: beyond ``huber`` radii the pull stops growing, so a far pair does not drag the arm into the body
    return torch.where(x < huber, x ** 2, 2 * huber * x - huber ** 2).mean()
