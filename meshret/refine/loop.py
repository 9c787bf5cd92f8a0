"""The refinement loop (:func:`refine_motion`): Adam on a spline correction of the target's rotations
until the loss stops falling; its settings (:class:`RefineOptions`), progress and summary line.
See :mod:`meshret.refine` for the terms and what they hold.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field, fields

import torch

from ..rotations import matrix_to_6d, rotation_6d_to_matrix
from ..skeleton import JOINT_INDEX
from .terms import RefinePair, dmi_term
from .timeline import lowpass, spline_basis

#: Joints that keep the starting motion: the hips (free, the facing random-walks under Adam: Angry →
#: Peasant_Man, 73° on average) and the legs (nothing the refinement fixes is in them; moved, the
#: feet would slide).
ROOT = ("Hips",)
LEGS = ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase")
#: The spine also keeps the starting motion by default: the torso's lean is what an upright source
#: means, and freed (within a few degrees of Copy) it bought nothing on the benchmark's 15 pairs
#: (penetration, contacts and hand directions the same to ±0.02) but up to 15.7° of deviation.
SPINE = ("Spine", "Spine1", "Spine2")
#: ``rec`` factors of joints that should move little (the torso's lean changes what the motion means).
STIFF_JOINTS = {"Spine": 10.0, "Spine1": 10.0, "Spine2": 10.0}
DEFAULT_WEIGHTS = {"dmi": 0.0, "rec": 0.05, "ef": 0.5, "smooth": 3000.0, "inside": 2000.0, "contact": 40.0,
                   "curve": 10000.0, "hand_dir": 4.0, "hand_keep": 60.0, "hand_torso": 50.0, "torso": 3.0}

@dataclass
class RefineOptions:
    """Settings of :func:`refine_motion` (defaults: ``meshret retarget --refine``)."""

    max_steps: int = 80  #: upper bound; the loop stops on convergence
    min_steps: int = 40  #: the adaptive gains need this many steps to settle
    tol: float = 1e-2  #: stop when the loss fell by less than this share over ``patience`` steps
    patience: int = 5
    lr: float = 0.05
    knot_spacing: int = 5  #: frames between spline knots
    weights: dict = field(default_factory=dict)  #: overrides of :data:`DEFAULT_WEIGHTS`
    smooth_init: bool = True  #: start the curve as a low-passed spline fit of the starting motion
    frame_stride: int = 5  #: each step sees every k-th frame, the offset rotating (knots are 5 frames apart)
    n_arm: int = 200  #: arm vertices sampled evenly for the push-out
    #: and the arm vertices the starting motion puts inside most often (:func:`~meshret.refine.terms.focus_sample`)
    n_focus: int = 100
    margin: float = 0.5  #: cm beyond the surface the push-out aims at
    contact_slack: float = 0.1  #: arm radii a contact pair may drift for free
    contact_huber: float | None = 2.0  #: arm radii beyond which a contact pair's pull is constant (Huber)
    contact_layout: str = "paper"  #: sensors of the contact term and count (the metric's)
    torso_free_deg: float = 4.0  #: hips/spine deviation from Copy allowed for free
    hand_keep_margin: float = 0.005  #: a frame's hand-direction cosine may fall this far below Copy's for free
    hand_slack: float = 0.02  #: share of the height a hand may leave its chest-frame goal for free
    fixed_joints: tuple = ROOT + LEGS + SPINE
    stiff_joints: dict = field(default_factory=lambda: dict(STIFF_JOINTS))
    adaptive: bool = True  #: raise the push-out's and the contacts' weights while their goals are missed
    inside_goal: float = 0.2  #: adaptive: the share of the start's inside arm samples to aim below
    contact_goal: float = 0.8  #: adaptive: the share of the start's contact term to aim below
    adapt_rate: float = 1.15  #: adaptive: factor per step on a weight whose goal is missed (÷ its root when met)
    adapt_max: float = 64.0  #: adaptive: the largest factor on a base weight
    smooth_guard: float = 1.02  #: adaptive: the positional acceleration's share of the start's that raises ``smooth``
    sdf_voxel: float = 1.0  #: cm, the body grid (:mod:`meshret.body_sdf`)
    seed: int = 0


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


class _Adam:
    """Adam (Kingma & Ba 2015; torch.optim.Adam's defaults: betas 0.9/0.999, eps 1e-8) on one tensor.

    Written out because ``torch.optim``'s first optimizer imports ``torch._dynamo``: 1.2-1.7 s of a
    ``meshret retarget --refine`` that takes 10 s in all. Tested against ``torch.optim.Adam``.
    """

    def __init__(self, param: torch.Tensor, lr: float, betas=(0.9, 0.999), eps: float = 1e-8):
        self.param, self.lr, (self.b1, self.b2), self.eps = param, lr, betas, eps
        self.m, self.v, self.k = torch.zeros_like(param), torch.zeros_like(param), 0

    @torch.no_grad()
    def step(self) -> None:
        g = self.param.grad
        self.k += 1
        self.m.mul_(self.b1).add_(g, alpha=1 - self.b1)
        self.v.mul_(self.b2).addcmul_(g, g, value=1 - self.b2)
        m_hat = self.m / (1 - self.b1 ** self.k)
        v_hat = self.v / (1 - self.b2 ** self.k)
        self.param.sub_(self.lr * m_hat / (v_hat.sqrt() + self.eps))


def format_summary(before: dict, after: dict) -> str:
    """One line: the summary's figures, before -> after."""
    b, a = before, after
    return (f"arm vertices inside (fast query) {100 * b['penetration']:.1f}% -> {100 * a['penetration']:.1f}% | "
            f"kept contacts {b['kept']:.2f} -> {a['kept']:.2f} | hand-direction cosine {b['hand_cosine']:.3f} -> "
            f"{a['hand_cosine']:.3f} | torso deviation from Copy max {b['torso_max']:.1f} -> {a['torso_max']:.1f} deg "
            f"(mean {b['torso_mean']:.1f} -> {a['torso_mean']:.1f}) | rotation jitter {b['rot_jitter']:.2f} -> "
            f"{a['rot_jitter']:.2f} rad/s^2 | jitter {b['jitter']:.3f} -> {a['jitter']:.3f} 1/s^2")


#: The adaptive gains: {weight: (the step's figure, compared with the start's same figure; the option
#: that gives the goal as a factor on the start's, or None for a goal of 0)}. Goals (``inside``,
#: ``contact``) are missed while the figure is above the factor times the start's; guards (``smooth``,
#: ``hand_keep``) keep a goal's raised weight from buying it with jitter or the hands' directions:
#: their weights rise while the step's positional acceleration is above ``smooth_guard`` × the
#: start's, or its mean hand-direction cosine more than ``hand_keep_margin`` below Copy's.
ADAPTIVE = {"inside": ("inside_share", "inside_goal"), "contact": ("contact", "contact_goal"),
            "smooth": ("smooth", "smooth_guard"), "hand_keep": ("hand_cos_deficit", None)}


def adapt_gains(gain: dict, terms: dict, ref: dict, opts) -> dict:
    """Update ``gain`` in place from one step's ``terms`` against the start's ``ref`` (same frames); returns
    {name: missed}. A missed goal multiplies its gain by ``adapt_rate``, a met one divides it by the
    rate's square root; gains stay within [1, ``adapt_max``]."""
    missed = {}
    for k, (figure, goal) in ADAPTIVE.items():
        if figure not in terms:
            continue
        value = float(terms[figure].detach())
        missed[k] = value > (getattr(opts, goal) * float(ref.get(figure, 0.0)) if goal else 0.0)
        g = gain[k] * opts.adapt_rate if missed[k] else gain[k] / opts.adapt_rate ** 0.5
        gain[k] = min(max(g, 1.0), opts.adapt_max)
    return missed


def converged(history: list[float], opts: RefineOptions, goals_missed: bool = False) -> bool:
    """True once ``min_steps`` are done, no adaptive goal is missed on this step (``goals_missed``) and the
    mean loss of the last ``patience`` steps is less than ``tol`` (relative) below the mean of the
    ``patience`` before; or at ``max_steps``.

    A missed goal keeps the loop going: its gain is still rising, so the loss (measured with the base
    weights) can look flat while the push-out is still winning ground (Hip Hop → AJ stopped at 42 steps
    with 0.48× Copy's penetration).
    """
    n, k = len(history), opts.patience
    if n >= opts.max_steps:
        return True
    if n < max(opts.min_steps, 2 * k) or goals_missed:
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
    base_w = dict(w)
    T = q_init.shape[0]
    bar = _Progress(progress, opts.max_steps + 3)
    torch.manual_seed(opts.seed)
    pair = RefinePair(source_motion, root, source, target, opts)
    bar.stage("sensors and body grid", f"({T} frames)", next_name="goals")
    q_src = pair.q_src
    basis = spline_basis(T, opts.knot_spacing)
    delta0 = torch.zeros(basis.shape[1], 22, 6)
    if opts.smooth_init:  # the network's output carries high-frequency noise the source has not
        residual = (q_init - q_src).reshape(T, -1)
        delta0 = lowpass(torch.linalg.lstsq(basis, residual).solution.reshape(-1, 22, 6), 3)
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
        dmi_terms = dmi_term(source_motion, bank, field_)
    pair.focus(q_start)
    before = pair.figures(q_start) if progress or report is not None else None
    bar.stage("goals", "(Copy's torso, the source's hands and contacts)", next_name="steps")
    opt = _Adam(delta, opts.lr)
    history: list[float] = []
    t_steps = time.perf_counter()
    stride = max(1, min(opts.frame_stride, T // 3))
    gain = {k: 1.0 for k in ADAPTIVE}
    if opts.adaptive:  # the start's figures on each frame subset: the goals are shares of them
        with torch.no_grad():
            ref = [pair.terms(q_start[fr], q_start, rec_weight, w, fr)
                   for fr in (torch.arange(k, T, stride) for k in range(stride))]
    while True:  # every step: every ``stride``-th frame from a rotating offset (all knots see gradient)
        frames = torch.arange(len(history) % stride, T, stride)
        q = q_base[frames] + torch.einsum("tn,njc->tjc", basis[frames], delta)
        terms = pair.terms(q, q_start, rec_weight, w, frames)
        missed = {}
        if opts.adaptive:
            missed = adapt_gains(gain, terms, ref[len(history) % stride], opts)
            w = {**w, **{k: base_w[k] * gain[k] for k in gain}}
        if dmi_terms is not None:
            terms["dmi"] = dmi_terms(q_base + torch.einsum("tn,njc->tjc", basis, delta), root)
        if w["curve"] > 0 and delta.shape[0] > 2:
            terms["curve"] = (delta[2:] - 2 * delta[1:-1] + delta[:-2]).pow(2).sum((-1, -2)).mean()
        loss = sum(w[k] * v for k, v in terms.items() if w.get(k, 0.0) > 0)
        delta.grad = None
        loss.backward()
        opt.step()
        history.append(float(sum(base_w[k] * v.detach() for k, v in terms.items() if base_w.get(k, 0.0) > 0)))
        if trace is not None:
            trace.append({k: float(v.detach()) for k, v in terms.items()})
        bar.step({"loss": f"{history[-1]:.4f}"})
        if converged(history, opts, any(missed.values())):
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
                           "before": before, "after": after, "gains": dict(gain)})
        if progress:
            bar.close()
            print(f"meshret refine: {format_summary(before, after)}", flush=True)
    bar.close()
    return q_out, root
