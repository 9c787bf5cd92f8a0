"""Test-time refinement of a retargeted clip for one exact (source, target) pair (``--refine N``).

Beyond the paper: starting from the network's output (or from Copy), N Adam steps on the target's
local rotations minimise

- ``dmi``: the DMI consistency with the source's field (the paper's cosine loss, on this pair), the
  source field *cleaned* (:mod:`meshret.fields.clean`): pairs whose hand sinks into the source's
  body ask for touching, not sinking;
- ``rec``: the distance to the source's rotations (a regulariser, small weight),
- ``ef``: the end effectors' global rotations,
- ``smooth``: the squared joint acceleration normalised by the target's height (no jitter),
- ``inside``: the exact push-out term (:class:`_InsideArms`): arm vertices that the penetration
  metric's winding number finds inside the target's torso, head or legs are pulled to the nearest
  body surface; the proxies of :mod:`meshret.losses.penetration` (``penetration`` on the posed
  sensors, ``vertex_penetration`` on a vertex sample) are available with a weight but off by
  default: they only see points within two arm radii of the surface and miss deep penetrations;
- ``curve``: the squared second difference of the correction over its knots (its angular
  acceleration): large corrections change slowly and add no rotation jitter;
- ``contact``: appendix B's contact error as a loss — hand/body sensor pairs closer than the arm
  diameter in the source must not move apart (in units of each body's arm radius), beyond a slack.

The correction is a cubic B-spline over time (knots every 5 frames), so it adds no jitter; each step
works on one window of 96 frames, the windows tiling the clip evenly; the learning rate follows a
cosine schedule down to a tenth. The root trajectory is kept (the explicit hip-height rule).

The ``inside`` weight (per frame) and the ``contact`` weight (per clip) carry multipliers that follow
goals set by Copy on the same pair (see :func:`refine_motion`, ``adaptive``); the contacts are
counted on the metric's sensors (``contact_layout``), whatever layout the model uses.

Measured (``benchmarks/bench_noisy_sources.py``): see the README's noisy-sources section.
"""

from __future__ import annotations

import torch

from .kinematics import expand_points, expand_vectors, forward_kinematics, lbs_points, lbs_vectors, skinning_transforms
from .losses import DMIConsistencyLoss, global_rotations, penetration_penalty
from .metrics.contact import kept_contacts_per_frame
from .rotations import matrix_to_6d, rotation_6d_to_matrix
from .sensors import pose_sensors
from .skeleton import ARM_PARTS, CANONICAL_PARENTS, END_EFFECTORS, JOINT_INDEX

#: Joints the refinement leaves as the initial motion has them. Every term but ``rec`` and ``ef`` is
#: blind to the body's facing, so a free root rotation random-walks under Adam (Angry → Peasant_Man
#: from Copy: the hips turned 73° on average, rotation jitter 1.17× the source's; fixed: 1.00×).
ROOT = ("Hips",)
#: ``rec`` factors of joints that should move little: free, the spine leans the torso away from the
#: arms instead of moving the arms (Angry → Peasant_Man: 45° on average), which changes what the
#: motion means; fixed, the arms cannot use a small lean (Angry → AJ keeps 0.26 of the source's
#: contacts against Copy's 0.30). At 10: 0.33, penetration 0.23× Copy.
STIFF_JOINTS = {"Spine": 10.0, "Spine1": 10.0, "Spine2": 10.0}
DEFAULT_WEIGHTS = {"dmi": 5.0, "rec": 0.05, "ef": 0.5, "smooth": 1000.0, "penetration": 0.0,
                   "vertex_penetration": 0.0, "inside": 500.0, "contact": 7.0,
                   "curve": 3000.0}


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
        return lbs_points(self.arm, A_R, A_t), lbs_points(self.body, A_R, A_t), n, g_pos, (A_R, A_t)


class _InsideArms:
    """The exact inside test of a sample of the target's arm vertices, and a push-out term for the inside ones.

    The proxy terms (:func:`~meshret.losses.penetration_penalty`) only see arm points within two
    arm radii of a body point, which misses the deep penetrations of noisy sources (Mousey's Angry:
    13.9 cm, 2.7 arm radii). Here the inside test is the penetration metric's own winding number
    (:mod:`meshret.metrics.penetration`: the capped body, ``w > 0.5``), evaluated without gradient
    on ``n_arm`` arm vertices; every inside vertex is pulled towards its nearest posed body vertex
    (a k-d tree per frame, the target detached) moved ``margin`` cm out along that vertex's normal:
    the pseudo-Huber distance ``sqrt(‖x − (c + m n)‖² / R² + ε²) − ε`` summed over the inside vertices
    over the number of sampled points. Its gradient points out of the body whatever the depth, with
    the same strength for a vertex 1 mm inside as for one 5 cm inside (the metric counts vertices),
    and the term is exactly zero once no sampled vertex is inside.
    """

    def __init__(self, character, n_arm: int = 400, margin: float = 0.5):
        import trimesh

        from .metrics.penetration import split_body

        self.split = split_body(character.faces, character.parts, character.vertices)
        a = self.split.arm_index
        self.arm_index = a[:: max(1, len(a) // n_arm)]
        self.body_index = self.split.body_index
        normals = torch.tensor(trimesh.Trimesh(character.vertices.numpy(), character.faces.numpy(),
                                               process=False).vertex_normals.copy(), dtype=torch.float32)
        w = character.weights
        self.all = expand_points(character.vertices, w)
        self.arm = self.all[self.arm_index]
        self.body_n = expand_vectors(normals[self.body_index], w[self.body_index])
        self.margin = float(margin)

    def inside(self, A_R: torch.Tensor, A_t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(T, N, 3, 3), (T, N, 3) skinning transforms -> the posed mesh (T, V, 3) and (T, A) bool: which
        sampled arm vertices are inside (no gradient)."""
        with torch.no_grad():
            posed = lbs_points(self.all, A_R, A_t)
            arm = posed[:, self.arm_index]
            T, A = arm.shape[:2]
            frame = torch.arange(T).repeat_interleave(A)
            wn = self.split.tree(self.split.extend(posed), arm.reshape(-1, 3), frame)
            return posed, (wn > 0.5).reshape(T, A)

    def term(self, A_R: torch.Tensor, A_t: torch.Tensor, radius: float, stride: int = 1,
             frame_weights: torch.Tensor | None = None, counts: list | None = None) -> torch.Tensor:
        """(T, N, 3, 3), (T, N, 3) skinning transforms -> the push-out term (differentiable in them).

        ``stride``: evaluate every ``stride``-th frame only (the refinement's correction is a linear
        curve between knots, so neighbouring frames carry the same information).
        ``frame_weights`` (T,): a factor per frame (the adaptive multipliers of :func:`refine_motion`).
        ``counts``: if given, the inside counts of the evaluated frames (every ``stride``-th) are appended.
        """
        from scipy.spatial import cKDTree

        A_R, A_t = A_R[::stride], A_t[::stride]
        arm = lbs_points(self.arm, A_R, A_t)  # (T, A, 3)
        posed, inside = self.inside(A_R.detach(), A_t.detach())
        T, A = inside.shape
        if counts is not None:
            counts.append(inside.sum(1))
        if not inside.any():
            return arm.sum() * 0.0
        with torch.no_grad():
            body = posed[:, self.body_index]
            normals = torch.nn.functional.normalize(lbs_vectors(self.body_n, A_R.detach()), dim=-1)
            goal = torch.zeros(T, A, 3)
            for t in inside.any(1).nonzero()[:, 0].tolist():
                i = inside[t].nonzero()[:, 0]
                _, j = cKDTree(body[t].numpy()).query(arm[t, i].detach().numpy())
                j = torch.as_tensor(j)
                goal[t, i] = body[t, j] + self.margin * normals[t, j]
        # pseudo-Huber in arm radii: a shallow vertex is pushed as firmly as a deep one (the metric
        # counts vertices, not depth), smooth at the goal
        eps = 0.05
        d = (((arm - goal) ** 2).sum(-1) / radius ** 2 + eps ** 2).sqrt() - eps
        if frame_weights is not None:
            d = d * frame_weights[::stride, None]
        return (d * inside).sum() / (T * A)


def contact_term(src_pts, tgt_pts, hands, body, valid, radius_src, radius_tgt, slack: float = 0.0,
                 src_normals=None) -> torch.Tensor:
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
    return (torch.relu(d_b - d_a - slack) ** 2)[ok].mean()


def update_multipliers(lam: torch.Tensor, violated: torch.Tensor, factor: float, low: float,
                       high: float) -> torch.Tensor:
    """Penalty multipliers: ×``factor`` where the goal is violated, ÷``factor`` elsewhere, within [low, high]."""
    return torch.where(violated, lam * factor, lam / factor).clamp(low, high)


def spline_basis(T: int, spacing: int) -> torch.Tensor:
    """(T, n) uniform cubic B-spline weights of ``n`` knots spaced ``spacing`` frames over ``T`` frames.

    The correction ``basis @ delta`` is twice continuously differentiable in time: unlike linear
    interpolation between knots it adds no acceleration spikes at the knots (joint jitter). Knots
    beyond the ends are clamped to the first / last one, so the end frames move freely.
    """
    n = max(2, -(-(T - 1) // spacing) + 1)
    u = torch.arange(T, dtype=torch.float64) * (n - 1) / max(T - 1, 1)
    k = u.floor().clamp(max=n - 2)
    f = u - k
    w = torch.stack([(1 - f) ** 3, 3 * f ** 3 - 6 * f ** 2 + 4, -3 * f ** 3 + 3 * f ** 2 + 3 * f + 1, f ** 3], 1) / 6
    idx = (k.long()[:, None] + torch.arange(-1, 3)).clamp(0, n - 1)
    basis = torch.zeros(T, n, dtype=torch.float64)
    basis.scatter_add_(1, idx, w)
    return basis.float()


def window_starts(T: int, F: int, steps: int, generator: torch.Generator) -> list[int]:
    """First frames of ``steps`` windows of ``F`` frames covering a ``T``-frame clip evenly.

    Each pass tiles the clip with windows ``F`` apart from a random offset (the end windows clamped
    into the clip), in a random order: every frame is in at least one window per pass, and window
    borders move from pass to pass.
    """
    if T <= F:
        return [0] * steps
    out: list[int] = []
    while len(out) < steps:
        offset = int(torch.randint(0, F, (1,), generator=generator))
        starts = torch.arange(offset - F, T, F).clamp(0, T - F).unique()
        out += [int(starts[i]) for i in torch.randperm(len(starts), generator=generator)]
    return out[:steps]


def slice_selection(selection, frames: slice):
    """A :class:`~meshret.fields.base.PairSelection` restricted to ``frames`` (its (B, T, ...) tensors)."""
    from dataclasses import replace

    groups = type(selection.groups)((k, replace(g, targets=g.targets[:, frames], valid=g.valid[:, frames]))
                                    for k, g in selection.groups.items())
    return replace(selection, groups=groups)


def slice_field(value, frames: slice):
    """A :class:`~meshret.fields.base.FieldValue` restricted to ``frames``."""
    from dataclasses import replace

    groups = type(value.groups)((k, replace(g, values=g.values[:, frames], vectors=g.vectors[:, frames],
                                            validity=g.validity[:, frames], targets=g.targets[:, frames]))
                                for k, g in value.groups.items())
    return type(value)(groups, value.columns)


def _lowpass(knots: torch.Tensor, passes: int) -> torch.Tensor:
    """(n, ...) knot values filtered ``passes`` times with [1/4, 1/2, 1/4] (the ends kept)."""
    d = knots
    for _ in range(passes if len(d) > 2 else 0):
        d = torch.cat([d[:1], 0.25 * d[:-2] + 0.5 * d[1:-1] + 0.25 * d[2:], d[-1:]])
    return d


def refine_motion(source_motion, q_init, root, source, target, bank, field, steps: int = 100, lr: float = 0.02,
                  weights: dict | None = None, progress: bool = False, knot_spacing: int = 5, frames_per_step: int = 96,
                  seed: int = 0, smooth_passes: int = 1, inside_stride: int = 5, contact_slack: float = 0.25,
                  smooth_init: bool = True, fixed_joints: tuple[str, ...] = ROOT,
                  stiff_joints: dict[str, float] | None = None, adaptive: bool = True,
                  contact_layout: str = "paper", inside_goal: float = 0.2, contact_margin: float = 0.02,
                  adaptive_factor: float = 1.2, inside_range: tuple[float, float] = (1.0, 4.0),
                  contact_range: tuple[float, float] = (0.2, 4.0),
                  trace: list | None = None):
    """Refine (T, 22, 6) rotations for the target; returns (q, root).

    The result is the source's rotations plus a smooth curve: a residual on the 6D rotations at knots
    every ``knot_spacing`` frames, a cubic B-spline in between, so refinement cannot add
    frame-to-frame jitter. With ``smooth_init`` the curve starts as the least-squares spline fit of
    the initial motion's departure from the source, low-passed over the knots (the network's output,
    window by window, carries
    high-frequency noise the source does not have: 1.17× the source's rotation jitter for the
    quickstart model on Angry → AJ); without it the initial motion is kept whole and the curve starts
    at 0. From Copy both are the same. Each step evaluates the losses on one window of
    ``frames_per_step`` frames (:func:`window_starts`; all frames when the clip is shorter).

    ``fixed_joints`` keep the initial motion's rotations (by default :data:`ROOT`); ``stiff_joints``
    (name -> factor, by default :data:`STIFF_JOINTS`) multiply the ``rec`` term on those joints.

    With ``adaptive`` (the default) the ``inside`` and ``contact`` weights carry multipliers, updated
    after every step (:func:`update_multipliers`) against goals measured once on Copy (the source's
    rotations on the target) for the same pair:

    - ``inside``, one per frame, updated on the frames the step's push-out saw: ×``adaptive_factor``
      where a frame still has more than ``inside_goal`` of Copy's inside arm vertices while the clip
      keeps Copy's share of contacts (below), ÷ elsewhere, within ``inside_range``. Contacts come
      first: pressed regardless, the push-out took Angry → AJ from the quickstart checkpoint to 0.12×
      Copy's penetration but 0.23 of the contacts against Copy's 0.30. The ``smooth`` term of each
      frame follows this multiplier;
    - ``contact``, one for the clip: ×``adaptive_factor`` while the clip keeps a smaller share of the
      source's hand contacts than Copy plus ``contact_margin`` (the kept-contact measure, from every
      frame's latest count, :func:`~meshret.metrics.contact.kept_contacts_per_frame`), ÷ otherwise,
      within ``contact_range``.
      Clip-wide, not per frame: a hand that Copy keeps inside the belly is "kept" there and cannot
      stay so once pushed out; contacts Copy lost elsewhere (other proportions) make up for it.

    One weight set cannot serve every body: the contact term that keeps AJ's contacts pulls
    Sporty_Granny's hands into her body where Copy had no contact to keep (Angry, the first 240
    frames: Copy 0.9 % of arm vertices inside, refined 6.3 % with contacts held, 0.6 % without). The
    multipliers relax the contacts once Copy's share is beaten and press the push-out where
    penetration stays; the goals are relative to Copy because some penetration is the target mesh's
    own (a shoulder folding under LBS) and no rotation removes it.
    """
    from .progress import progress_bar

    w = {**DEFAULT_WEIGHTS, **(weights or {})}
    T = q_init.shape[0]
    coords, parts = bank.coords, bank.parts
    src, tgt = bank.select(torch.tensor([0])), bank.select(torch.tensor([1]))
    q_src = source_motion.rotations[None]
    with torch.no_grad():
        posed_src = pose_sensors(src["sensors"], src["sensor_weights"], rotation_6d_to_matrix(q_src),
                                 source_motion.root[None], src["offsets"], CANONICAL_PARENTS)
    dense = _DenseBody(target)
    inside = _InsideArms(target) if w.get("inside", 0.0) > 0 else None
    ee = [JOINT_INDEX[n] for n in END_EFFECTORS]
    with torch.no_grad():
        glob_src = global_rotations(q_src, ee)
    dmi = DMIConsistencyLoss()
    h = float(target.height)
    R_arm = tgt["arm_radius"]
    arm = (parts == ARM_PARTS[0]) | (parts == ARM_PARTS[1])
    from .sensors.bones import BONE_INDEX

    # contacts on the metric's sensors, whatever layout the model was trained with: on the quickstart
    # model's 144 sensors, Angry -> AJ kept Copy's share by their own count (the multiplier fell to
    # its floor) but 0.24 by the metric's 288, against Copy's 0.30
    from .bank import CharacterBank

    cbank = CharacterBank.from_characters([source, target], contact_layout)
    c_src, c_tgt = cbank.select(torch.tensor([0])), cbank.select(torch.tensor([1]))
    c_body = ~((cbank.parts == ARM_PARTS[0]) | (cbank.parts == ARM_PARTS[1]))
    hands = torch.isin(cbank.coords[:, 0].long(), torch.tensor([BONE_INDEX["LeftHand"], BONE_INDEX["RightHand"]]))
    both_valid = c_src["sensor_valid"][0] & c_tgt["sensor_valid"][0]
    hand_idx, body_idx = hands.nonzero()[:, 0], c_body.nonzero()[:, 0]

    def kept_contacts(posed_window, frames):
        """(F, S, 3) the target's contact sensors -> (F,) kept and (F,) all source contacts (the metric's count)."""
        return kept_contacts_per_frame(c_posed_src[frames, :, 0], posed_window, hand_idx, body_idx,
                                       c_src["sensor_valid"][0], c_tgt["sensor_valid"][0],
                                       float(src["arm_radius"][0]), float(R_arm[0]))
    with torch.no_grad():
        c_posed_src = pose_sensors(c_src["sensors"], c_src["sensor_weights"], rotation_6d_to_matrix(q_src),
                                   source_motion.root[None], c_src["offsets"], CANONICAL_PARENTS)[0]

    def contact_sensors(R_window, frames):
        """(1, F, 22, 3, 3) rotations -> (F, S, 3) the target's contact sensors, posed."""
        return pose_sensors(c_tgt["sensors"], c_tgt["sensor_weights"], R_window, root[None, frames],
                            c_tgt["offsets"], CANONICAL_PARENTS)[0, :, :, 0]
    basis = spline_basis(T, knot_spacing)
    delta0 = torch.zeros(basis.shape[1], 22, 6)
    if smooth_init:
        residual = (q_init - q_src[0]).reshape(T, -1)
        delta0 = _lowpass(torch.linalg.lstsq(basis, residual).solution.reshape(-1, 22, 6), 3)
        q_init = q_src[0]
    delta = delta0.clone().requires_grad_(True)
    rec_weight = torch.ones(22, 1)
    for name, factor in (STIFF_JOINTS if stiff_joints is None else stiff_joints).items():
        rec_weight[JOINT_INDEX[name]] = float(factor)
    if fixed_joints:  # no gradient, so Adam never moves them (the initial motion's rotation is kept)
        free = torch.ones(1, 22, 1)
        free[:, [JOINT_INDEX[n] for n in fixed_joints]] = 0.0
        delta.register_hook(lambda g: g * free)
    opt = torch.optim.Adam([delta], lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(steps, 1), eta_min=0.1 * lr)
    gen = torch.Generator().manual_seed(seed)
    F = min(T, frames_per_step)
    with torch.no_grad():  # the source's pairs and (cleaned) field, once for the whole clip
        sel_all = field.select(posed_src, src["sensor_valid"], parts)
        field_src_all = field.compute(posed_src, sel_all, src["sensor_valid"], tgt["sensor_valid"], coords,
                                      height=src["height"])
        if hasattr(field, "clean_source"):
            field_src_all = field.clean_source(field_src_all, posed_src, src["arm_radius"])
    adaptive = adaptive and inside is not None
    lam_in, lam_c = torch.ones(T), torch.ones(())  # per-frame push-out, one clip-wide contact multiplier
    if adaptive:  # Copy's (the source's rotations on the target) per-frame figures: the goals
        copy_inside, copy_kept, copy_pairs = torch.zeros(T), torch.zeros(T), torch.zeros(T)
        with torch.no_grad():
            for a in range(0, T, F):
                sl = slice(a, a + F)
                R0 = rotation_6d_to_matrix(q_src[0, sl])
                copy_inside[sl] = inside.inside(*dense.pose(R0, root[sl])[4])[1].sum(1).float()
                k, n = kept_contacts(contact_sensors(R0[None], sl), sl)
                copy_kept[sl], copy_pairs[sl] = k.float(), n.float()
        kept_now = copy_kept.clone()  # every frame's latest kept count (Copy's until a step sees it)
        kept_goal = copy_kept.sum() + contact_margin * copy_pairs.sum()
    bar = progress_bar(window_starts(T, F, steps, gen), total=steps, desc="meshret refine", disable=not progress)
    for s in bar:
        sl = slice(s, s + F)
        q = q_init[sl] + torch.einsum("tn,njc->tjc", basis[sl], delta)
        R = rotation_6d_to_matrix(q)[None]
        sel, field_src = slice_selection(sel_all, sl), slice_field(field_src_all, sl)
        posed = pose_sensors(tgt["sensors"], tgt["sensor_weights"], R, root[None, sl], tgt["offsets"], CANONICAL_PARENTS)
        field_pred = field.compute(posed, sel, tgt["sensor_valid"], src["sensor_valid"], coords, height=tgt["height"])
        terms = {"dmi": dmi({"field_src": field_src, "field_pred": field_pred})}
        terms["rec"] = (((q - q_src[0, sl]) ** 2) * rec_weight).mean()
        terms["ef"] = (global_rotations(q, ee) - glob_src[0, sl]).pow(2).sum((-1, -2)).mean()
        arm_pts, body_pts, body_n, joints, skin_tf = dense.pose(R[0], root[sl])
        if F >= 3:
            acc = joints[2:] - 2 * joints[1:-1] + joints[:-2]
            # where the push-out is pressed, smoothness is pressed as much: the multipliers trade
            # penetration against the fidelity terms, not against jitter (Angry -> Man from Copy,
            # rotation jitter 1.08x the source's without, 0.97x with)
            fw = lam_in[sl][1:-1, None].clone() if adaptive else torch.ones(F - 2, 1)
            terms["smooth"] = ((acc ** 2).sum(-1) * fw).mean() / h ** 2 * 900.0
        else:
            terms["smooth"] = torch.zeros(())
        sv = tgt["sensor_valid"][:, ~arm][:, None].expand(1, F, -1)
        pv = tgt["sensor_valid"][:, arm][:, None].expand(1, F, -1)
        if w["penetration"] > 0:
            terms["penetration"] = penetration_penalty(posed[:, :, arm, 0], posed[:, :, ~arm, 0],
                                                       posed[:, :, ~arm, 1], R_arm, sv, pv)
        if w["vertex_penetration"] > 0:
            terms["vertex_penetration"] = penetration_penalty(arm_pts[None], body_pts[None], body_n[None], R_arm)
        counts: list = []
        if inside is not None:
            terms["inside"] = inside.term(*skin_tf, float(R_arm[0]), stride=inside_stride,
                                          frame_weights=lam_in[sl].clone(), counts=counts)
        c_posed = contact_sensors(R, sl)
        terms["contact"] = contact_term(c_posed_src[sl, :, 0], c_posed, hands, c_body, both_valid,
                                        src["arm_radius"][0], R_arm[0], contact_slack,
                                        c_posed_src[sl, :, 1]) * lam_c
        if adaptive:  # raise the push-out where a frame keeps too much of Copy's penetration, the
            # contacts while the clip keeps fewer of the source's contacts than Copy does
            kept_now[sl] = kept_contacts(c_posed.detach(), sl)[0].float()
            short = kept_now.sum() < kept_goal
            lam_c = update_multipliers(lam_c, short, adaptive_factor, *contact_range)
            # the push-out is pressed only while the clip keeps Copy's contacts: contacts first
            idx = torch.arange(s, s + F)[::inside_stride]
            lam_in[idx] = update_multipliers(lam_in[idx], (counts[0] > inside_goal * copy_inside[idx]) & ~short,
                                             adaptive_factor, *inside_range)
        if w["curve"] > 0 and delta.shape[0] > 2:  # the correction's own acceleration, over all knots
            terms["curve"] = (delta[2:] - 2 * delta[1:-1] + delta[:-2]).pow(2).sum((-1, -2)).mean()
        loss = sum(w[k] * v for k, v in terms.items())
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if trace is not None:
            trace.append({**{k: float(v.detach()) for k, v in terms.items()},
                          "lam_inside": float(lam_in.mean()), "lam_contact": float(lam_c)})
        if progress:
            bar.set_postfix({k: f"{float(v.detach()):.4f}" for k, v in terms.items()})
    with torch.no_grad():
        d = _lowpass(delta.detach(), smooth_passes)  # windows meet without steps
        q_full = q_init + torch.einsum("tn,njc->tjc", basis, d)
        q_out = matrix_to_6d(rotation_6d_to_matrix(q_full))
    return q_out, root
