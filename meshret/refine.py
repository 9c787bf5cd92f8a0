"""Test-time refinement of a retargeted clip for one exact (source, target) pair (``--refine [N]``).

Starting from the network's output (a checkpoint) or from Copy (``--ckpt none``), Adam moves a smooth
correction of the target's local rotations — a cubic B-spline over time, knots every
``knot_spacing`` frames (:func:`spline_basis`), so it adds no frame-to-frame jitter — over the
**whole clip at every step** until the loss stops falling (relative decrease under ``tol`` over
``patience`` steps; at most ``max_steps``). The hips and legs keep the starting motion (the root
trajectory is the explicit hip-height rule); the spine, neck, head and arms move. The terms
(:data:`DEFAULT_WEIGHTS`) hold what a viewer sees of the source:

- ``hand_dir``: the directions hand → head (each hand) and left hand → right hand, as the source's
  (``1 − cos``; the posture metric of :mod:`meshret.metrics.posture`);
- ``hand_torso``: each hand's position in the chest's frame (``Spine2``), the source's scaled by the
  ratio of arm lengths, beyond a slack of ``hand_slack`` × the target's height;
- ``torso``: the hips' and spine joints' global rotations within ``torso_free_deg`` of Copy's
  (an upright source stays upright; squared hinge on ``1 − cos`` of the angle);
- ``contact``: appendix B's contact error as a loss on the metric's sensors (``contact_layout``):
  hand/body sensor pairs in contact in the source keep their *clean* distance (a source hand sunk in
  its own body counts as touching the surface, see :func:`contact_term`);
- ``inside``: arm vertices (a sample, every ``frame_stride``-th frame) inside the target's body are
  pushed out to ``margin`` cm beyond the surface. The query is the fast signed-distance grid of
  :mod:`meshret.body_sdf` (built once per character, cached), with the body's transforms detached:
  the push moves the arm to the surface, never the body away from it;
- ``smooth`` (joint accelerations over the height) and ``curve`` (the correction's own second
  difference over its knots): positional and rotational smoothness;
- ``rec`` (distance to the starting rotations, the spine stiffer, :data:`STIFF_JOINTS`) and ``ef``
  (end effectors' global rotations as the source's): small regularisers;
- ``dmi``: the paper's DMI consistency with the source's cleaned field — off by default (weight 0):
  on a whole clip it costs more than all other terms together, and the explicit hand, contact and
  push-out terms carry what it did (issue 15).

Issue 15 replaced the windowed, 400-step refinement with exact winding numbers per step (104–263 s a
clip, the torso folded 90° forward on some pairs): see the README's refinement section for the figures.
At the end (``progress``) it prints penetration, kept contacts, hand-direction cosine, torso deviation
and jitter, before → after.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field, fields

import torch

from .kinematics import expand_points, forward_kinematics, lbs_points, skinning_transforms
from .losses import DMIConsistencyLoss, global_rotations
from .metrics.contact import kept_contacts_per_frame
from .metrics.posture import TORSO_JOINTS, hand_direction_cosine_per_frame, hand_vectors, torso_deviation
from .rotations import matrix_to_6d, rotation_6d_to_matrix
from .sensors import pose_sensors
from .skeleton import ARM_PARTS, CANONICAL_PARENTS, END_EFFECTORS, JOINT_INDEX

#: Joints that keep the starting motion: the hips (free, the facing random-walks under Adam: Angry →
#: Peasant_Man, 73° on average) and the legs (nothing the refinement fixes is in them; moved, the
#: feet would slide).
ROOT = ("Hips",)
LEGS = ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase")
#: ``rec`` factors of joints that should move little (the torso's lean changes what the motion means).
STIFF_JOINTS = {"Spine": 10.0, "Spine1": 10.0, "Spine2": 10.0}
DEFAULT_WEIGHTS = {"dmi": 0.0, "rec": 0.05, "ef": 0.5, "smooth": 1000.0, "inside": 600.0, "contact": 15.0,
                   "curve": 3000.0, "hand_dir": 4.0, "hand_torso": 50.0, "torso": 3.0}
_CHEST = JOINT_INDEX["Spine2"]
_HANDS = (JOINT_INDEX["LeftHand"], JOINT_INDEX["RightHand"])


@dataclass
class RefineOptions:
    """Settings of :func:`refine_motion` (defaults: ``meshret retarget --refine``)."""

    max_steps: int = 80  #: upper bound; the loop stops on convergence
    min_steps: int = 15
    tol: float = 1e-2  #: stop when the loss fell by less than this share over ``patience`` steps
    patience: int = 5
    lr: float = 0.05
    knot_spacing: int = 5  #: frames between spline knots
    weights: dict = field(default_factory=dict)  #: overrides of :data:`DEFAULT_WEIGHTS`
    smooth_init: bool = True  #: start the curve as a low-passed spline fit of the starting motion
    frame_stride: int = 5  #: each step sees every k-th frame, the offset rotating (knots are 5 frames apart)
    n_arm: int = 200  #: arm vertices sampled for the push-out
    margin: float = 0.5  #: cm beyond the surface the push-out aims at
    contact_slack: float = 0.25  #: arm radii a contact pair may drift for free
    contact_layout: str = "paper"  #: sensors of the contact term and count (the metric's)
    torso_free_deg: float = 4.0  #: hips/spine deviation from Copy allowed for free
    hand_slack: float = 0.02  #: share of the height a hand may leave its chest-frame goal for free
    fixed_joints: tuple = ROOT + LEGS
    stiff_joints: dict = field(default_factory=lambda: dict(STIFF_JOINTS))
    sdf_voxel: float = 1.0  #: cm, the body grid (:mod:`meshret.body_sdf`)
    seed: int = 0


def _arm_sample(target, n_arm: int) -> torch.Tensor:
    """(A,) indices of up to ``n_arm`` arm vertices, those bound to the shoulders/chest left out (they sit
    on the shoulder cut, where no rotation of the arm moves them out)."""
    parts, w = target.parts, target.weights
    arm = (parts == ARM_PARTS[0]) | (parts == ARM_PARTS[1])
    attached = w[:, [JOINT_INDEX[n] for n in ("LeftShoulder", "RightShoulder", "Spine2")]].sum(1) > 0.3
    idx = (arm & ~attached).nonzero()[:, 0]
    return idx[:: max(1, len(idx) // n_arm)]


class _Progress:
    """One tqdm bar over every stage on a terminal; off a terminal, one line per stage."""

    def __init__(self, enabled: bool, total: int):
        from tqdm.auto import tqdm

        self.enabled = enabled
        self.tty = enabled and sys.stderr.isatty()
        self.bar = tqdm(total=total, desc="meshret refine: sensors", disable=not self.tty, leave=False)
        self.t0 = self.t = time.perf_counter()

    def stage(self, name: str, detail: str = "", n: int = 1, next_name: str | None = None) -> None:
        now = time.perf_counter()
        self.bar.update(n)
        if next_name:
            self.bar.set_description(f"meshret refine: {next_name}")
        if self.enabled and not self.tty:
            print(f"meshret refine: {name}{' ' + detail if detail else ''} ({now - self.t:.1f} s)", flush=True)
        self.t = now

    def step(self, postfix: dict) -> None:
        self.bar.update(1)
        self.bar.set_postfix(postfix, refresh=False)

    def close(self) -> None:
        self.bar.close()


class _Pair:
    """Everything refinement needs of one (source, target) pair, computed once (no gradient)."""

    def __init__(self, source_motion, root, source, target, opts: RefineOptions):
        from .body_sdf import body_sdf
        from .bank import CharacterBank
        from .sensors.bones import BONE_INDEX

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
        self.arm_index = _arm_sample(target, opts.n_arm)
        self.arm = expand_points(target.vertices[self.arm_index], target.weights[self.arm_index])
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
            g_copy, _ = forward_kinematics(R_src, root, self.offsets, CANONICAL_PARENTS)
        self.torso_idx = [JOINT_INDEX[n] for n in TORSO_JOINTS]
        self.g_copy = g_copy
        self.ee = [JOINT_INDEX[n] for n in END_EFFECTORS]
        with torch.no_grad():
            self.glob_src_ee = global_rotations(q_src, self.ee)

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
                                        self.r_src, self.r_tgt, o.contact_slack, src_sensors[:, :, 1])
        if w.get("inside", 0.0) > 0:
            A_R, A_t = skinning_transforms(g_rot, g_pos, self.rest)
            x = lbs_points(self.arm, A_R, A_t)
            s = self.sdf.query(x, A_R.detach(), A_t.detach())  # the body is the fixed reference
            d = torch.relu(o.margin - s) / self.r_tgt
            eps = 0.05  # pseudo-Huber: a shallow vertex pushed as firmly as a deep one (the metric counts)
            t["inside"] = (((d ** 2 + eps ** 2).sqrt() - eps) * (d > 0)).mean()
        return t

    def figures(self, q: torch.Tensor) -> dict:
        """The summary's figures of (T, 22, 6) rotations (no gradient)."""
        from .metrics.jitter import jitter, rotation_jitter

        with torch.no_grad():
            R = rotation_6d_to_matrix(q)
            g_rot, g_pos = forward_kinematics(R, self.root, self.offsets, CANONICAL_PARENTS)
            A_R, A_t = skinning_transforms(g_rot[::2], g_pos[::2], self.rest)
            inside = self.sdf.inside(lbs_points(self.arm, A_R, A_t), A_R, A_t)
            kept, pairs = kept_contacts_per_frame(self.src_sensors[:, :, 0], self.contact_sensors(R, self.root), self.hand_idx,
                                                  self.body_idx, self.c_src["sensor_valid"][0],
                                                  self.c_tgt["sensor_valid"][0], self.r_src, self.r_tgt)
            dev = torso_deviation(g_rot, self.g_copy)
            return {"penetration": float(inside.float().mean()),
                    "kept": float(kept.sum() / pairs.sum()) if int(pairs.sum()) else 1.0,
                    "hand_cosine": float(hand_direction_cosine_per_frame(self.j_src, g_pos).mean()),
                    "torso_max": float(dev.max()), "torso_mean": float(dev.mean()),
                    "rot_jitter": float(rotation_jitter(g_rot)), "jitter": float(jitter(g_pos[None], self.h))}


def format_summary(before: dict, after: dict) -> str:
    """One line: the summary's figures, before -> after."""
    b, a = before, after
    return (f"arm vertices inside (fast query) {100 * b['penetration']:.1f}% -> {100 * a['penetration']:.1f}% | "
            f"kept contacts {b['kept']:.2f} -> {a['kept']:.2f} | hand-direction cosine {b['hand_cosine']:.3f} -> "
            f"{a['hand_cosine']:.3f} | torso deviation from Copy max {b['torso_max']:.1f} -> {a['torso_max']:.1f} deg "
            f"(mean {b['torso_mean']:.1f} -> {a['torso_mean']:.1f}) | rotation jitter {b['rot_jitter']:.2f} -> "
            f"{a['rot_jitter']:.2f} rad/s^2 | jitter {b['jitter']:.3f} -> {a['jitter']:.3f} 1/s^2")


def converged(history: list[float], opts: RefineOptions) -> bool:
    """True once ``min_steps`` are done and the mean loss of the last ``patience`` steps is less than ``tol``
    (relative) below the mean of the ``patience`` before; or at ``max_steps``."""
    n, k = len(history), opts.patience
    if n >= opts.max_steps:
        return True
    if n < max(opts.min_steps, 2 * k):
        return False
    old, new = sum(history[-2 * k:-k]) / k, sum(history[-k:]) / k  # means: the frame subsets rotate
    return old - new < opts.tol * abs(old)


def refine_motion(source_motion, q_init, root, source, target, bank=None, field_=None, options: RefineOptions | None = None,
                  *, steps: int | None = None, progress: bool = False, trace: list | None = None,
                  report: dict | None = None, **overrides):
    """Refine (T, 22, 6) starting rotations ``q_init`` on ``target`` (30 fps); returns (q, root).

    Args:
        source_motion: the source clip at 30 fps (its rotations are Copy's).
        q_init: (T, 22, 6) the starting motion: the network's output, or Copy.
        root: (T, 3) the target's root trajectory (kept).
        source, target: the two Characters; ``bank`` (the model's layout) and ``field_`` are only used
            by the optional ``dmi`` term.
        options: :class:`RefineOptions`; ``steps`` sets ``max_steps``; keyword ``overrides`` set fields.
        progress: a bar over every stage (a line per stage off a terminal) and the summary line.
        trace: if given, one dict of the terms per step is appended.
        report: if given, filled with ``steps``, ``converged``, ``seconds`` and the ``before``/``after`` figures.
    """
    opts = options or RefineOptions()
    known = {f.name for f in fields(RefineOptions)}
    bad = set(overrides) - known
    if bad:
        raise TypeError(f"refine_motion: unknown option(s) {', '.join(sorted(bad))}; known: {', '.join(sorted(known))}")
    from dataclasses import replace

    opts = replace(opts, **overrides, **({"max_steps": int(steps)} if steps else {}))
    w = {**DEFAULT_WEIGHTS, **(opts.weights or {})}
    T = q_init.shape[0]
    bar = _Progress(progress, opts.max_steps + 3)
    torch.manual_seed(opts.seed)
    pair = _Pair(source_motion, root, source, target, opts)
    bar.stage("sensors and body grid", f"({T} frames)", next_name="goals")
    q_src = pair.q_src
    basis = spline_basis(T, opts.knot_spacing)
    delta0 = torch.zeros(basis.shape[1], 22, 6)
    if opts.smooth_init:  # the network's output carries high-frequency noise the source has not
        residual = (q_init - q_src).reshape(T, -1)
        delta0 = _lowpass(torch.linalg.lstsq(basis, residual).solution.reshape(-1, 22, 6), 3)
        q_base = q_src
    else:
        q_base = q_init
    with torch.no_grad():
        q_start = q_base + torch.einsum("tn,njc->tjc", basis, delta0)
    rec_weight = torch.ones(22, 1)
    for name, factor in opts.stiff_joints.items():
        rec_weight[JOINT_INDEX[name]] = float(factor)
    delta = delta0.clone().requires_grad_(True)
    if opts.fixed_joints:  # no gradient, so Adam never moves them (the starting motion's rotation is kept)
        free = torch.ones(1, 22, 1)
        free[:, [JOINT_INDEX[n] for n in opts.fixed_joints]] = 0.0
        delta.register_hook(lambda g: g * free)
    dmi_terms = None
    if w.get("dmi", 0.0) > 0 and bank is not None and field_ is not None:
        dmi_terms = _dmi_setup(source_motion, bank, field_)
    before = pair.figures(q_start) if progress or report is not None else None
    bar.stage("goals", "(Copy's torso, the source's hands and contacts)", next_name="steps")
    opt = torch.optim.Adam([delta], lr=opts.lr)
    history: list[float] = []
    t_steps = time.perf_counter()
    stride = max(1, min(opts.frame_stride, T // 3))
    while True:  # every step: every ``stride``-th frame from a rotating offset (all knots see gradient)
        frames = torch.arange(len(history) % stride, T, stride)
        q = q_base[frames] + torch.einsum("tn,njc->tjc", basis[frames], delta)
        terms = pair.terms(q, q_start, rec_weight, w, frames)
        if dmi_terms is not None:
            terms["dmi"] = dmi_terms(q_base + torch.einsum("tn,njc->tjc", basis, delta), root)
        if w["curve"] > 0 and delta.shape[0] > 2:
            terms["curve"] = (delta[2:] - 2 * delta[1:-1] + delta[:-2]).pow(2).sum((-1, -2)).mean()
        loss = sum(w[k] * v for k, v in terms.items() if w.get(k, 0.0) > 0)
        opt.zero_grad()
        loss.backward()
        opt.step()
        history.append(float(loss.detach()))
        if trace is not None:
            trace.append({k: float(v.detach()) for k, v in terms.items()})
        bar.step({"loss": f"{history[-1]:.4f}"})
        if converged(history, opts):
            break
    done = len(history) < opts.max_steps
    bar.stage("steps", f"{len(history)} ({'converged' if done else 'the maximum'})", n=0, next_name="summary")
    with torch.no_grad():
        q_out = matrix_to_6d(rotation_6d_to_matrix(q_base + torch.einsum("tn,njc->tjc", basis, delta.detach())))
    if before is not None:
        after = pair.figures(q_out)
        bar.stage("summary", n=opts.max_steps - len(history) + 1)
        if report is not None:
            report.update({"steps": len(history), "converged": done, "seconds": time.perf_counter() - t_steps,
                           "before": before, "after": after})
        if progress:
            bar.close()
            print(f"meshret refine: {format_summary(before, after)}", flush=True)
    bar.close()
    return q_out, root


def _dmi_setup(source_motion, bank, field_):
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
