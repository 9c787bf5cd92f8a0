"""Arm placement: an output stage that puts the hands on the source's contacts and the arms out of the body.

The light network (:mod:`meshret.nets.light`) predicts a smooth residual on the arm joints; trained on
this CPU for two hours it keeps the arms near Copy (held-out penetration 0.95× Copy, contact error
1.46×, issue 14). Where a hand must go and where an arm must not be are geometry, not a pattern to learn
from a few hundred clips: this stage computes both from the characters' sensors, surface samples and
body signed-distance grid, per frame, and moves the arms there with an analytic two-bone solve. It has
no weights and reads the network's pose (or Copy's), so any checkpoint can use it; it is differentiable
in the pose (a loss could train a network through it; the bundled one was not).

With ``residual_sigma`` the incoming pose's change from Copy's (a network's residual) is first low-passed
over time. Then, per frame and side (left, right), on the target posed with the incoming rotations:

1. **Contact transfer** (the DMI field's idea, for the near pairs only). A hand sensor ``k`` within
   ``reach`` arm radii of a body sensor ``l`` on the source has the offset ``o = F_l^A (p_k − p_l)`` in
   ``l``'s tangent frame ``F = [n; t; b]``, scaled by ``R_B / R_A``, its normal part at least
   ``contact_margin`` arm radii (a source hand sunk into its own body is put just above the surface,
   or with ``mirror`` as far outside as it is inside: the pair keeps the distance the metric compares).
   On the target it should sit at ``p̂ = q_l + (F_l^B)ᵀ o``: the same place on the same semantic sensor,
   at the distance the Contact Error compares. The hand's displacement is the weighted mean of
   ``p̂ − p_k`` over the pairs, weights ``w = clamp(reach − a, 0, 1)`` with ``a = ‖p_k − p_l‖ / R_A``
   (1 for every pair the metric counts as a contact, fading to 0 one radius beyond); the hand moves by
   that times ``α = max w``.
2. **Push-out.** Arm surface samples (:mod:`meshret.sensors.samples`) inside the body's signed-distance
   grid (:mod:`meshret.body_sdf`; without one, behind the tangent plane of the nearest body sample) are
   pushed along the field's gradient to ``margin`` cm outside, at most ``max_push`` arm radii a pass.
   The upper arm's pushes turn the arm about the shoulder (divided by the sample's fraction along the
   bone), the forearm's and the hand's move the wrist (``contact_push`` of it while the hand holds a
   contact). Each segment's displacement is the push-weighted mean of its samples' (the deepest dominate).
3. **Two-bone solve.** The wrist goes to its goal (bone lengths kept; out of reach it stops at the
   reach), the elbow turns about the shoulder–wrist axis towards its hint; the upper arm's and the
   forearm's global rotations change by the rotation that takes their (bone, hinge) frames to the new
   ones, and the hand keeps its global orientation. Clavicles, spine, head and legs are untouched: the
   torso's orientation is the incoming one exactly. With ``swivel_sigma`` the elbow hints' swivel about
   the shoulder → wrist-goal axis is low-passed over time first, so a bent arm does not flip its elbow;
   with ``soft_reach`` every solve eases the goal in over the last share of the reach (soft IK), so an
   arm leaving full extension does not snap its elbow out.

After the passes, two guards compare each side's arm with Copy's in the distance grid
(:func:`arm_sink_depths`, per side and strided frame): ``sink_guard`` puts an arm sunk deeper than
Copy's (its samples' mean depth) back towards Copy's in proportion to the excess
(:func:`sink_back_share`); ``sink_share_search``, last, moves it back only by the least of
``0, 1/n, …, 1`` of the way that leaves at most that share more of its samples inside than Copy's
(:func:`sink_search_share`), so a contact the arm reaches from outside the body is kept. Last,
``direction_search`` turns the two arms back towards Copy's by the least pair of such shares that leaves
the hands pointing (to the head, to each other) no more than that cosine further from the source's
directions than Copy's (:func:`direction_search_share`; with ``direction_spares_contacts`` not where a
hand holds a source contact; with ``straight_hint`` a turn whose elbow hint lies on the shoulder → wrist
axis takes the placed arm's elbow instead).

Options measured and removed (their figures are in the README's "Its output stage"): a push-out limit
that kept the source's contact pairs (``contact_slack``), a guard on the share of arm samples inside
(``sink_share_guard``, superseded by ``sink_share_search``), keeping a pair of clapping hands together
(``hand_pair``), a low-pass of the stage's whole change (``correction_sigma``), a final re-solve of the
elbows' swivel (``final_swivel_sigma``).

The displacements are low-passed over time (Gaussian, ``sigma`` frames) so the stage adds little
jitter; a touch shorter than the low-pass would keep only a fraction of its pull (a hand brushing a
thigh for three frames, a fifth), so each frame first takes the strongest contact within
``contact_hold`` frames (:func:`hold_peaks`) and the low-pass ramps the hand in and out around it.
The stage runs ``passes`` times (each pass re-poses what it moved). Being low-passed, the displacements
can be computed on every ``stride``-th frame only and interpolated (the solve still runs on every
frame): stride 3 is about 3× faster with wrists within 0.13 cm of the every-frame result on average
(Angry, Mousey → Goblin_D_Shareyko). Measured on the held-out
real pairs (README, "Arm placement"): contact error falls well below Copy's, penetration stays near it.

Shapes: see :func:`place_arms`. Units: cm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from ..frame_threads import map_frame_ranges
from ..kinematics import forward_kinematics
from ..metrics.posture import hand_vectors
from ..rotations import matrix_to_6d, rotation_6d_to_matrix, shortest_arc_rotation
from ..sensors import pose_sensors
from ..sensors.samples import ARM_SAMPLINGS, proxy_signed_distance
from ..skeleton import CANONICAL_PARENTS, JOINT_INDEX

SIDES = ("Left", "Right")
#: an upper-arm sample nearer the shoulder than this fraction of the bone moves the elbow as if it were here
MIN_FRACTION = 0.6


@dataclass
class PlacementOptions:
    """Settings of :func:`place_arms` (the recipe's ``placement:`` node)."""

    reach: float = 3.0  #: arm radii: source pairs nearer than this pull the hand (weight 1 up to reach − 1)
    margin: float = 0.5  #: cm the pushed arm samples keep outside the body
    push_reach: float = 4.0  #: arm radii: an arm sample this far from every body sample is outside
    sigma: float = 5.0  #: frames, the temporal Gaussian on the displacements (0: none)
    passes: int = 2  #: solve, re-pose, solve
    contact: bool = True
    push: bool = True
    contact_margin: float = 0.4  #: arm radii: the transferred hand offsets' normal part is at least this
    contact_push: float = 1.0  #: share of the wrist's push-out kept while the hand holds a contact
    contact_passes: int = 2  #: the first passes place the hands on the contacts; the rest only push out
    max_push: float = 0.5  #: arm radii: the most a pass's push-out moves an elbow or a wrist
    stride: int = 1  #: frames: contacts and push-outs are computed on every stride-th frame and interpolated
    arm_samples: int = 256  #: surface samples on the arms the push-out reads (meshret.retarget draws them)
    #: how those samples are spread: ``"area"`` over the arms' surface, ``"vertex"`` over the arm vertices
    #: (the penetration metric's measure; :func:`meshret.sensors.samples.surface_samples`)
    arm_sampling: str = "area"
    mirror: bool = False  #: a source hand sunk into its own body is placed as far outside the target's (not on it)
    #: frames: each frame takes the hand's strongest contact pull within this many frames before the
    #: low-pass (``sigma``), so a brief touch is reached, not averaged away (0: each frame's own)
    contact_hold: int = 0
    #: share in [0, 1] of the incoming arms' change from Copy undone where the source's hand is near its
    #: body (the source's contact strength α of step 1, low-passed): an incoming pose that is Copy plus a
    #: network's residual keeps the residual away from contacts, and near them the hands are placed from
    #: Copy's arms (needs ``q_copy``; 0: the incoming pose as it is)
    copy_near_contacts: float = 0.0
    #: cm, or None (off): after the passes, where a placed arm sits deeper inside the target's body than
    #: Copy's (its arm samples' mean depth inside the distance grid, per side and frame) the arm is put
    #: back towards Copy's, fully where the excess reaches this much (linearly up to it, low-passed): the
    #: stage never sinks an arm much further into the body than Copy does (needs ``q_copy`` and the grid)
    sink_guard: float | None = None
    #: share in [0, 1), or None (off): after the passes (and the guard above), each side's placed arm goes
    #: back towards Copy's only as far as it must: the least of ``0, 1/n, …, 1`` of the way (``n`` =
    #: ``sink_steps``) at which the share of its arm samples inside the body exceeds Copy's by at most
    #: this (low-passed); a contact the arm reaches from outside is kept, one it reaches only through the
    #: body (a hand under a coat's flare, on a thigh) is given up as far as the body asks (needs
    #: ``q_copy`` and the grid)
    sink_share_search: float | None = None
    sink_steps: int = 4  #: the shares ``sink_share_search`` tries (``sink_steps`` + 1, 0 and 1 included)
    #: cosine, or None (off): last, the arms go back towards Copy's by the least
    #: shares of ``0, 1/n, …, 1`` of the way (``n`` = ``sink_steps``; both sides searched together) at which
    #: the frame's hand directions (hand → head, hand → hand, against the source's: what the
    #: hand-direction cosine compares) are at most this below Copy's (low-passed; needs ``q_copy``)
    direction_search: float | None = None
    #: with ``direction_search``: its share is scaled by ``1 − s·α`` per side (α: step 1's contact strength
    #: of that hand; ``s`` this value, true = 1), so a hand held on a source contact keeps the contact's
    #: place (a share in [0, 1] spares it that much)
    direction_spares_contacts: bool | float = False
    #: with ``direction_search``: the arms turn back towards Copy's along a path continuous in time
    #: (:func:`arms_toward_copy_continuous`) instead of the 6D lerp, which at a partial share between a
    #: contact-placed arm and Copy's far from it swaps the hand from side to side between frames
    continuous_blend: bool = False
    #: with ``direction_search``: the wrists follow straight lines from the placed arms' positions to
    #: Copy's (from the shoulder; :func:`arms_toward_copy_positions`, two-bone solve, the elbow's swivel and
    #: the bones' twist the continuous rotation path's, never reset, the swivel angle low-passed by
    #: ``swivel_sigma``), and the search scores its candidate shares on those wrists, so where the rotation
    #: path would go back to the shorter way round the hands do not swap sides between frames
    position_blend: bool = False
    #: frames, or None (off): each pass's elbow hints have their swivel about the shoulder → wrist-goal
    #: axis low-passed over time with a Gaussian of this many frames (:func:`smooth_swivel`), so a bent arm
    #: whose hint lies almost on that axis does not flip its elbow round it from one frame to the next
    swivel_sigma: float | None = None
    #: share of the arm's length, or None (off): every solve eases the wrist goal in over this last share
    #: of the reach (soft IK, :func:`two_bone`): where a goal comes back within reach of a straight arm
    #: the elbow's offset from the shoulder → wrist axis grows as the square root of the shortfall, a
    #: one-frame snap of the elbow; eased, it grows smoothly
    soft_reach: float | None = None
    #: frames, or None (off): first of all, the incoming rotations' change from Copy's (``q − q_copy`` in 6D,
    #: a network's residual) is low-passed over time with a Gaussian of this many frames
    #: (:func:`smooth_correction` from Copy; joints the residual never moves stay Copy's exactly): the
    #: bundled network's latents, computed on every 3rd frame and interpolated linearly, make its residual
    #: piecewise linear in time, a 3-frame zigzag in the wrists' acceleration (needs ``q_copy``)
    residual_sigma: float | None = None
    #: cm, or None (off): with ``position_blend``, where the turn's elbow hint lies within this of the
    #: shoulder → wrist-goal axis, the placed arm's own elbow fills in (:func:`arms_toward_copy_positions`
    #: ``straight_hint_cm``)
    straight_hint: float | None = None
    #: frames, or None (``sigma``): the sink guards' and the searches' shares are held at their peak over
    #: twice this many frames each way and low-passed with a Gaussian of this many (:func:`share_over_clip`),
    #: so a share that comes and goes does not swing the arm between two poses far apart within ``sigma``
    share_sigma: float | None = None

    def __post_init__(self) -> None:
        from ..errors import ConfigError

        if self.sink_share_search is not None and not 0.0 <= float(self.sink_share_search) < 1.0:
            raise ConfigError(f"placement.sink_share_search: expected a share in [0, 1) or null, got "
                              f"{self.sink_share_search!r}")
        if not 0.0 <= float(self.direction_spares_contacts) <= 1.0:
            raise ConfigError(f"placement.direction_spares_contacts: expected true, false or a share in [0, 1], got "
                              f"{self.direction_spares_contacts!r}")
        if self.direction_search is not None and not 0.0 <= float(self.direction_search) <= 2.0:
            raise ConfigError(f"placement.direction_search: expected a cosine tolerance in [0, 2] or null, got "
                              f"{self.direction_search!r}")
        if self.share_sigma is not None and not float(self.share_sigma) >= 0.0:
            raise ConfigError(f"placement.share_sigma: expected frames >= 0 or null, got {self.share_sigma!r}")
        if self.soft_reach is not None and not 0.0 <= float(self.soft_reach) <= 0.5:
            raise ConfigError(f"placement.soft_reach: expected a share of the arm's length in [0, 0.5] or null, "
                              f"got {self.soft_reach!r}")
        for key in ("straight_hint", "residual_sigma"):
            if getattr(self, key) is not None and not float(getattr(self, key)) >= 0.0:
                raise ConfigError(f"placement.{key}: expected a number >= 0 or null, got {getattr(self, key)!r}")
        if self.swivel_sigma is not None and not float(self.swivel_sigma) >= 0.0:
            raise ConfigError(f"placement.swivel_sigma: expected frames >= 0 or null, got {self.swivel_sigma!r}")
        if self.arm_sampling not in ARM_SAMPLINGS:
            raise ConfigError(f"placement.arm_sampling: expected one of {', '.join(map(repr, ARM_SAMPLINGS))}, got "
                              f"{self.arm_sampling!r}")
        if int(self.sink_steps) < 1:
            raise ConfigError(f"placement.sink_steps: expected a whole number of at least 1, got {self.sink_steps!r}")


def _frame(x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
    """(..., 3) bone direction and hinge -> (..., 3, 3) orthonormal columns ``[x, h⊥, x × h⊥]``."""
    x = F.normalize(x, dim=-1)
    h = F.normalize(h - (h * x).sum(-1, keepdim=True) * x, dim=-1)
    return torch.stack([x, h, torch.linalg.cross(x, h, dim=-1)], -1)


def two_bone(S, E, W, W_goal, E_hint, soft_reach: float | None = None):
    """New elbow and wrist positions for a wrist goal, the elbow turned towards a hint.

    Args:
        S, E, W: (..., 3) shoulder (upper-arm joint), elbow and wrist positions, cm.
        W_goal: (..., 3) where the wrist should go; E_hint: (..., 3) where the elbow would like to be.
        soft_reach: share of the arm's length, or None: the goal's distance past ``(1 − soft_reach)`` of
            the reach is eased in exponentially (soft IK: ``d0 + s (1 − exp(−(d − d0) / s))``), so the
            elbow does not snap where the goal moves about at the end of the reach (near a straight arm
            the elbow moves many times as far as the wrist).

    Returns:
        ``(E_new, W_new)`` (..., 3): bone lengths ``|E − S|`` and ``|W − E|`` kept; ``W_new`` is the goal,
        or the nearest reachable point on the shoulder–goal line.
    """
    a = (E - S).norm(dim=-1, keepdim=True)
    b = (W - E).norm(dim=-1, keepdim=True)
    dv = W_goal - S
    dist = dv.norm(dim=-1, keepdim=True)
    d = dist.clamp((a - b).abs() + 1e-3, a + b - 1e-3)
    if soft_reach:  # soft IK: the last share of the reach approached exponentially (no elbow snap)
        soft = float(soft_reach) * (a + b)
        d0 = a + b - soft
        # the exponent clamped: where the branch is not taken (goals far inside the reach) an unclamped
        # exp((d0 - dist) / soft) overflows for a small share, and torch.where's gradient would be NaN
        eased = d0 + soft * (1.0 - torch.exp(-(dist - d0).clamp(min=0.0) / soft))
        d = torch.where(d > d0, eased, d)
    u = F.normalize(dv, dim=-1)
    pole = E_hint - S
    v = pole - (pole * u).sum(-1, keepdim=True) * u
    fallback = E - S - ((E - S) * u).sum(-1, keepdim=True) * u  # the current swivel
    v = torch.where(v.norm(dim=-1, keepdim=True) > 1e-4, v, fallback)
    v = F.normalize(v + 1e-6, dim=-1)
    cos_a = ((a * a + d * d - b * b) / (2 * a * d)).clamp(-1.0, 1.0)
    E_new = S + a * (cos_a * u + torch.sqrt((1 - cos_a ** 2).clamp(min=0.0)) * v)
    return E_new, S + d * u


def _bone_rotation(x_old, x_new, h_old, h_new):
    """The global rotation change of a bone: (bone, hinge) frame to frame; a plain swing where the arm
    is too straight for its hinge to be defined."""
    R_frame = _frame(x_new, h_new) @ _frame(x_old, h_old).transpose(-1, -2)
    R_swing = shortest_arc_rotation(F.normalize(x_old, dim=-1), F.normalize(x_new, dim=-1))
    ok = (h_old.norm(dim=-1) > 1e-2 * x_old.norm(dim=-1) ** 2) & (h_new.norm(dim=-1) > 1e-2 * x_new.norm(dim=-1) ** 2)
    return torch.where(ok[..., None, None], R_frame, R_swing)


def solve_arms(R_local, g_rot, g_pos, wrist_goal, elbow_hint, soft_reach: float | None = None,
               keep_still: bool = True):
    """Local rotations with both arms solved (see :func:`two_bone`).

    Args:
        R_local: (B, T, 22, 3, 3) local rotations; g_rot, g_pos: their global rotations and positions.
        wrist_goal, elbow_hint: (B, T, 2, 3) per side (left, right), cm.
        soft_reach: :func:`two_bone`'s.
        keep_still: an arm whose goal and hint are its own wrist and elbow keeps its rotations exactly
            (False: it is solved too, which reproduces it to the reach clamp's 1e-3 cm, and the gradient
            reaches the goal there: a network head that starts at zero displacement needs it).

    Returns:
        (B, T, 22, 3, 3) local rotations; only the upper arms, forearms and hands change (the hands keep
        their global orientation).
    """
    out = R_local.clone()
    for i, side in enumerate(SIDES):
        jS, jA, jF, jH = (JOINT_INDEX[f"{side}{n}"] for n in ("Shoulder", "Arm", "ForeArm", "Hand"))
        S, E, W = g_pos[:, :, jA], g_pos[:, :, jF], g_pos[:, :, jH]
        E2, W2 = two_bone(S, E, W, wrist_goal[:, :, i], elbow_hint[:, :, i], soft_reach)
        h_old = torch.linalg.cross(E - S, W - E, dim=-1)
        h_new = torch.linalg.cross(E2 - S, W2 - E2, dim=-1)
        G_arm = _bone_rotation(E - S, E2 - S, h_old, h_new) @ g_rot[:, :, jA]
        G_fore = _bone_rotation(W - E, W2 - E2, h_old, h_new) @ g_rot[:, :, jF]
        # an arm asked to stay stays exactly (a straight arm would otherwise bend by the reach clamp)
        still = (((wrist_goal[:, :, i] - W).norm(dim=-1) < 1e-4) & ((elbow_hint[:, :, i] - E).norm(dim=-1) < 1e-4))
        still = still & keep_still
        still = still[..., None, None]
        out[:, :, jA] = torch.where(still, R_local[:, :, jA], g_rot[:, :, jS].transpose(-1, -2) @ G_arm)
        out[:, :, jF] = torch.where(still, R_local[:, :, jF], G_arm.transpose(-1, -2) @ G_fore)
        out[:, :, jH] = torch.where(still, R_local[:, :, jH], G_fore.transpose(-1, -2) @ g_rot[:, :, jH])
    return out


def gaussian_smooth(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """(B, T, ...) -> the same, low-passed over T with a Gaussian of ``sigma`` frames (edges replicated)."""
    if sigma <= 0 or x.shape[1] < 3:
        return x
    r = max(1, int(3 * sigma))
    k = torch.exp(-0.5 * (torch.arange(-r, r + 1, dtype=x.dtype, device=x.device) / sigma) ** 2)
    k = (k / k.sum()).reshape(1, 1, -1)
    B, T = x.shape[:2]
    flat = x.reshape(B, T, -1).transpose(1, 2).reshape(-1, 1, T)
    y = F.conv1d(F.pad(flat, (r, r), mode="replicate"), k)
    return y.reshape(B, -1, T).transpose(1, 2).reshape(x.shape)


def hold_max(x: torch.Tensor, radius: int) -> torch.Tensor:
    """(B, T, ...) -> the same, each frame's value the largest within ``radius`` frames of it."""
    if radius <= 0 or x.shape[1] < 2:
        return x
    B, T = x.shape[:2]
    flat = x.reshape(B, T, -1).transpose(1, 2).reshape(-1, 1, T)
    y = F.max_pool1d(flat, 2 * radius + 1, stride=1, padding=radius)
    return y.reshape(B, -1, T).transpose(1, 2).reshape(x.shape)


def share_over_clip(share: torch.Tensor, idx: torch.Tensor, T: int, opts: PlacementOptions) -> torch.Tensor:
    """A guard's or search's (B, T', 2) shares on the frames ``idx`` -> (B, T, 2) on every frame:
    interpolated, then low-passed with ``opts.sigma``; with ``opts.share_sigma`` held at their peak over
    ``2 share_sigma`` frames each way and low-passed with that wider Gaussian instead (a share still
    reaches ~0.95 of a peak it holds for one frame, and changes four times slower at σ twice as wide)."""
    share = interpolate_frames(share, idx, T) if len(idx) < T else share
    if opts.share_sigma is None:
        return gaussian_smooth(share, opts.sigma)
    return gaussian_smooth(hold_max(share, int(round(2 * float(opts.share_sigma)))), float(opts.share_sigma))


def every_nth_frame(T: int, stride: int) -> torch.Tensor:
    """(T',) the frames ``0, stride, 2 stride, ...`` and the last one (all T frames for ``stride <= 1``)."""
    idx = torch.arange(0, T, max(1, int(stride)))
    if idx[-1] != T - 1:
        idx = torch.cat([idx, torch.tensor([T - 1])])
    return idx


def interpolate_frames(y: torch.Tensor, idx: torch.Tensor, T: int) -> torch.Tensor:
    """(B, T', ...) values on the increasing frames ``idx`` (first 0, last T − 1) -> (B, T, ...), linear
    between them."""
    if len(idx) == 1:
        return y.expand(y.shape[0], T, *y.shape[2:])
    t = torch.arange(T)
    hi = torch.searchsorted(idx, t).clamp(1, len(idx) - 1)
    lo = hi - 1
    w = ((t - idx[lo]).to(y.dtype) / (idx[hi] - idx[lo]).to(y.dtype)).reshape(1, T, *([1] * (y.ndim - 2)))
    return y[:, lo] * (1.0 - w) + y[:, hi] * w


def hold_peaks(alpha: torch.Tensor, value: torch.Tensor, radius: int):
    """Each frame takes the strongest contact within ``radius`` frames (the nearest among equals).

    A touch that lasts a few frames would otherwise be averaged away by the temporal low-pass (a hand
    brushing a thigh for 3 frames keeps a fifth of its pull); held over the window first, the low-pass
    then ramps the hand in and out around it. (Holding each sensor pair's weight instead, with each
    frame's own source offsets, fails: the offsets of pairs a few arm radii apart, scaled by the arm
    radii's ratio, send the hand far off on a character with thick arms.)

    Args:
        alpha: (B, T, ...) contact strengths in [0, 1]; value: (B, T, ..., C) what goes with them (the
            displacement already scaled by ``alpha``).
        radius: frames either side (0: unchanged).

    Returns:
        ``(alpha, value)`` of the chosen frame, the same shapes.
    """
    if radius <= 0 or alpha.shape[1] < 2:
        return alpha, value
    T = alpha.shape[1]
    off = torch.arange(-int(radius), int(radius) + 1)
    at = torch.arange(T)[:, None] + off[None]  # (T, W) the window's frames
    src = at.clamp(0, T - 1)
    extra = [1] * (alpha.ndim - 2)
    score = alpha[:, src] - 1e-3 * off.abs().to(alpha.dtype).reshape(1, 1, -1, *extra)  # nearer wins a tie
    score = torch.where(((at >= 0) & (at < T)).reshape(1, T, -1, *extra), score, torch.full_like(score, -1.0))
    pick = src.reshape(1, T, -1, *extra).expand_as(score).gather(2, score.argmax(2, keepdim=True)).squeeze(2)
    return alpha.gather(1, pick), value.gather(1, pick[..., None].expand(*pick.shape, value.shape[-1]))


@dataclass
class SourceContacts:
    """One hand's source pairs within reach, frame by frame (what :func:`contact_displacement` reads of
    the source; the same in every pass of the stage, so computed once).

    ``pair``: (N, 4) the ``(item, frame, k, l)`` of each pair with weight (positions in ``hands`` and
    ``body``); ``weight`` (N,); ``offset`` (N, 3) the hand sensor from the body sensor in the latter's
    source tangent frame, cm; ``weight_sum`` and ``alpha`` (B, T): the weights' sum and max per frame."""

    pair: torch.Tensor
    weight: torch.Tensor
    offset: torch.Tensor
    weight_sum: torch.Tensor
    alpha: torch.Tensor


def source_contacts(posed_src, hands, body, radius_src, reach: float, valid_src=None, valid_tgt=None) -> SourceContacts:
    """The source side of :func:`contact_displacement` (arguments as there)."""
    rs = radius_src.reshape(-1, 1, 1, 1)
    pk, pl = posed_src[:, :, hands, 0], posed_src[:, :, body, 0]  # (B, T, K, 3), (B, T, L, 3)
    a = torch.cdist(pk, pl) / rs  # (B, T, K, L)
    w = (reach - a).clamp(0.0, 1.0)
    if valid_src is not None:
        ok = (valid_src[:, hands, None] & valid_src[:, None, body]).to(w.dtype)
        w = w * ok[:, None]
    if valid_tgt is not None:
        ok = (valid_tgt[:, hands, None] & valid_tgt[:, None, body]).to(w.dtype)
        w = w * ok[:, None]
    w = w * (hands[:, None] != body[None, :]).to(w.dtype)
    # only pairs within reach carry weight (a few per frame of K × L): the offsets, goals and their mean
    # are computed on those alone, then summed back per frame (the dense (B, T, K, L, 3, 3) product was
    # most of the stage's time)
    b, t, k, l = (w > 0).nonzero(as_tuple=True)
    o = torch.einsum("nij,nj->ni", posed_src[b, t, body[l], 1:], pk[b, t, k] - pl[b, t, l])  # source frame
    alpha = w.flatten(2).amax(-1) if w.shape[2] * w.shape[3] else w.sum((-1, -2)) * 0
    return SourceContacts(torch.stack([b, t, k, l], 1), w[b, t, k, l], o, w.sum((-1, -2)), alpha)


def contact_displacement(posed_src, posed_tgt, hands, body, radius_src, radius_tgt, reach: float,
                         valid_src=None, valid_tgt=None, normal_margin: float = 0.0, mirror: bool = False,
                         contacts: SourceContacts | None = None):
    """Where each hand should move to hold the source's contacts (step 1 of the module).

    Args:
        posed_src, posed_tgt: (B, T, S, 4, 3) posed sensors on the source and on the target.
        hands: (K,) hand sensor indices of one side; body: (L,) body sensor indices.
        radius_src, radius_tgt: (B,) arm radii, cm. valid_src, valid_tgt: (B, S) bool or None.
        normal_margin: arm radii, the least normal part of a transferred offset.
        mirror: a negative normal part (the source's hand inside its own body) is mirrored to the outside,
            not cut to 0: the pair keeps its distance (the Contact Error's ``a``) without the hand entering
            the target.
        contacts: :func:`source_contacts` of the same arguments, if the caller has it (``posed_src`` is
            then not read).

    Returns:
        ``(delta, alpha)``: (B, T, 3) the hand's displacement (cm) and (B, T) its contact strength in [0, 1].
    """
    if contacts is None:
        contacts = source_contacts(posed_src, hands, body, radius_src, reach, valid_src, valid_tgt)
    b, t, k, l = contacts.pair.unbind(1)
    bl = body[l]
    B, T = contacts.alpha.shape
    scale = (radius_tgt / radius_src)[b][:, None]
    o = contacts.offset
    o = torch.cat([o[:, :1].abs() if mirror else o[:, :1].clamp(min=0.0), o[:, 1:]], -1) * scale
    if normal_margin:
        o = torch.cat([o[:, :1].clamp(min=normal_margin * radius_tgt[b][:, None]), o[:, 1:]], -1)
    disp = posed_tgt[b, t, bl, 0] + torch.einsum("nij,ni->nj", posed_tgt[b, t, bl, 1:], o) - posed_tgt[b, t, hands[k], 0]
    num = torch.zeros(B * T, 3, dtype=disp.dtype, device=disp.device).index_add(0, b * T + t,
                                                                                contacts.weight[:, None] * disp)
    delta = num.reshape(B, T, 3) / contacts.weight_sum.clamp(min=1e-6)[..., None]
    return delta, contacts.alpha


def push_displacement(arm_pts, arm_seg, arm_frac, body_pts, body_nrm, radius_tgt, margin: float, reach: float):
    """Elbow and wrist displacements that take the arm samples out of the body (step 2 of the module).

    Args:
        arm_pts: (B, T, P, 3) posed arm samples; arm_seg: (P,) 0 upper arm, 1 forearm or hand, per side
            (2 × side + segment, 0..3); arm_frac: (P,) fraction along the upper arm (upper-arm samples).
        body_pts, body_nrm: (B, T, Q, 3) posed body samples and their outward normals.
        radius_tgt: (B,) cm.

    Returns:
        ``(elbow, wrist)``: (B, T, 2, 3) displacements per side, cm.
    """
    B, T = arm_pts.shape[:2]
    far = (reach * radius_tgt).reshape(-1, 1).expand(B, T)
    s, n = proxy_signed_distance(arm_pts, body_pts, body_nrm, reach=far, return_normals=True)  # inf: far away
    depth = (margin - s).clamp(min=0.0).nan_to_num(0.0, posinf=0.0)  # (B, T, P)
    return segment_displacements(depth, n, arm_seg, arm_frac)


def sdf_pushes(arm_pts, sdf, A_R, A_t, margin: float):
    """Per-sample push-outs from a body signed-distance grid (:class:`~meshret.body_sdf.BodySDF`).

    Args:
        arm_pts: (B, T, P, 3) posed arm samples (B = 1); A_R, A_t: (B, T, 22, 3, 3), (B, T, 22, 3) the
            pose's skinning transforms (the body is the reference: no gradient flows into it).

    Returns:
        ``(depth, direction)``: (B, T, P) how far inside ``margin`` each sample is (cm, 0 outside) and
        (B, T, P, 3) the outward direction (the distance field's normalised gradient).
    """
    x = arm_pts.detach()[0]
    R, t = A_R[0].detach(), A_t[0].detach()
    depth, piece = sdf.push_depths(x, R, t, margin)  # (T, P): the pushed samples and the piece pushing each
    direction = torch.zeros_like(x)
    fi, pi = (depth > 0).nonzero(as_tuple=True)  # the field's gradient is needed where a sample pushes only
    if len(fi):
        g = sdf.piece_gradient(x[fi, pi], R[fi], t[fi], piece[fi, pi])
        direction[fi, pi] = F.normalize(g, dim=-1)
    return depth[None], direction[None]


def segment_displacements(depth, direction, arm_seg, arm_frac):
    """(B, T, P) depths and (B, T, P, 3) directions of the arm samples -> (elbow, wrist) (B, T, 2, 3):
    per segment the depth-weighted mean push (upper-arm pushes over the sample's fraction along the bone).
    ``arm_seg``, ``arm_frac``: (P,) for one target, or (B, P) one row per batch item."""
    push = depth[..., None] * direction
    if arm_seg.ndim == 2:  # per item: broadcast over the frames
        arm_seg, arm_frac = arm_seg[:, None], arm_frac[:, None]
    out = []
    for seg in range(4):
        m = (arm_seg == seg).to(push.dtype)
        scale = 1.0 / arm_frac.clamp(min=MIN_FRACTION) if seg % 2 == 0 else torch.ones_like(arm_frac)
        wgt = depth * m
        out.append((wgt[..., None] * push * scale[..., None]).sum(-2) / wgt.sum(-1).clamp(min=1e-6)[..., None])
    return torch.stack([out[0], out[2]], 2), torch.stack([out[1], out[3]], 2)


def arm_sample_segments(weights: torch.Tensor, rows: torch.Tensor, offsets: torch.Tensor, n_arm: int):
    """Which arm segment each arm sample follows, and where along the upper arm it lies.

    Args:
        weights: (*B, P, 22) sample skin weights; rows: (*B, P, 4, 3) rest samples; offsets: (*B, 22, 3)
            rest offsets (``*B``: none for one target, one per batch item for many).

    Returns:
        ``(segment, fraction)``: (*B, n_arm) long ``2 × side + (0 upper arm / clavicle, 1 forearm / hand)``
        and (*B, n_arm) the fraction along the upper arm (shoulder joint 0, elbow 1), clipped to [0, 1].
    """
    from ..sensors.fk import rest_positions_from_offsets

    rest = rest_positions_from_offsets(offsets, CANONICAL_PARENTS)
    w = weights[..., :n_arm, :]
    pts = rows[..., :n_arm, 0, :]
    seg = torch.zeros(w.shape[:-1], dtype=torch.long, device=w.device)
    frac = torch.ones(w.shape[:-1], dtype=w.dtype, device=w.device)
    for i, side in enumerate(SIDES):
        upper = [JOINT_INDEX[f"{side}{n}"] for n in ("Shoulder", "Arm")]
        lower = [JOINT_INDEX[f"{side}{n}"] for n in ("ForeArm", "Hand")]
        wu, wl = w[..., upper].sum(-1), w[..., lower].sum(-1)
        mine = (wu + wl) > 0.5
        seg = torch.where(mine, 2 * i + (wl > wu).long(), seg)
        S, E = rest[..., JOINT_INDEX[f"{side}Arm"], :], rest[..., JOINT_INDEX[f"{side}ForeArm"], :]
        axis = (E - S)[..., None, :]
        f = (((pts - S[..., None, :]) * axis).sum(-1) / (axis * axis).sum(-1)).clamp(0.0, 1.0)
        frac = torch.where(mine & (wl <= wu), f, frac)
    return seg, frac


def hand_sensor_sides(coords: torch.Tensor, bones, hands: torch.Tensor) -> list[torch.Tensor]:
    """The hand sensors split by side: [(K_left,), (K_right,)] indices (by the layout's bone names)."""
    names = [getattr(b, "name", b) for b in bones]
    bone = coords[hands, 0].long()
    return [hands[torch.tensor([names[int(b)].startswith(side) for b in bone], dtype=torch.bool)]
            for side in SIDES]


ARM_CHAIN = ("Shoulder", "Arm", "ForeArm", "Hand")  #: the joints :func:`arms_toward_copy` moves, parents first


#: share under which :func:`arms_toward_copy_continuous` may go back to the shorter way round (a jump of at
#: most this share of a turn, 3.6°, where the arm is hardly being moved)
RESET_SHARE = 0.01
#: degrees: how far past 180° :func:`arms_toward_copy_continuous` follows a relative rotation round before
#: it goes back to the shorter way (half-way between two arms far apart the longer way turns the hand away
#: from both); and the rounds of that check (each finds the first such frame of every stretch)
LONG_WAY_DEG = 30.0
RESET_ROUNDS = 8
#: share over which :func:`arms_toward_copy_positions` fades its low-passed elbow swivel in (an arm not
#: being moved stays exactly where it was)
SWIVEL_FADE_SHARE = 0.05


def arms_toward_copy_continuous(q, q_copy, share, long_way_deg: float | None = LONG_WAY_DEG):
    """:func:`arms_toward_copy` along a path continuous in time: each arm joint turns from ``q``'s rotation
    towards ``q_copy``'s about their relative rotation's axis by ``share`` of its angle, the relative
    rotation's quaternion kept on the side of the previous frame's while the arm is being moved (so the
    angle runs past 180° instead of jumping to the other way round), and put back on the shorter way
    wherever the side's share is under :data:`RESET_SHARE` (and on the first frame) or the path has gone
    ``long_way_deg`` (:data:`LONG_WAY_DEG`; None: never) past 180° (so it never turns the long way round by
    much). Where the two arms are far apart (a hand placed on a contact, its forearm 110–120° from Copy's)
    the 6D lerp and the shortest-arc slerp both swap the hand from side to side between frames at a
    partial share; this does not. (B, T, 22, 6) rotations, ``share`` (B, T, 2) -> (B, T, 22, 6)."""
    from ..rotations import matrix_to_quaternion, rotvec_to_matrix

    out = q.clone()
    B, T = q.shape[:2]
    frames = torch.arange(T, device=q.device).reshape(1, T).expand(B, T)
    for i, side in enumerate(SIDES):
        idx = [JOINT_INDEX[f"{side}{name}"] for name in ARM_CHAIN]
        R0, R1 = rotation_6d_to_matrix(q[:, :, idx]), rotation_6d_to_matrix(q_copy[:, :, idx])
        dq = matrix_to_quaternion(R0.transpose(-1, -2) @ R1)  # (B, T, 4 joints, 4) x, y, z, w
        # each frame's sign: the shorter way at the last reset frame, flipped as often since as the
        # quaternion changed sides between neighbouring frames (a product of ±1 by the parity of a count)
        flips = torch.cat([torch.zeros_like(dq[:, :1, :, 0], dtype=torch.long),
                           ((dq[:, 1:] * dq[:, :-1]).sum(-1) < 0).long()], 1).cumsum(1)  # (B, T, 4)
        short = torch.where(dq[..., 3] < 0, -1.0, 1.0)
        reset = (share[:, :, i] < RESET_SHARE)[..., None].expand_as(flips).clone()
        reset[:, 0] = True
        for _ in range(RESET_ROUNDS):  # a frame whose continued path has gone too far round is a reset too
            start = torch.where(reset, frames[..., None], torch.zeros_like(flips)).cummax(1).values  # (B, T, 4)
            sign = short.gather(1, start) * (1.0 - 2.0 * ((flips - flips.gather(1, start)) % 2))
            if long_way_deg is None:  # the path goes on round as far as the arm turns
                far = torch.zeros_like(reset)
                break
            far = (dq[..., 3] * sign) < -math.sin(math.radians(long_way_deg) / 2)  # w = cos(angle / 2)
            if not bool((far & ~reset).any()):
                break
            reset = reset | far
        dq = dq * torch.where(far, short, sign)[..., None]
        v = dq[..., :3]
        sin = v.norm(dim=-1, keepdim=True)
        angle = 2.0 * torch.atan2(sin, dq[..., 3:])  # [0, 2π): past π where the path went on round
        rotvec = v / sin.clamp(min=1e-12) * angle * share[:, :, i, None, None]
        out[:, :, idx] = matrix_to_6d(R0 @ rotvec_to_matrix(rotvec))
    return out


def arms_toward_copy_positions(q, q_copy, share, offsets, swivel_sigma: float | None = None,
                               straight_hint_cm: float | None = None, soft_reach: float | None = None):
    """:func:`arms_toward_copy_continuous`, then each arm re-solved (:func:`solve_arms`) so that its wrist
    lies ``share`` of the straight line from ``q``'s wrist to ``q_copy``'s, both taken from the shoulder
    (the upper-arm joint) on the target's ``offsets`` (B, 22, 3) cm (Copy's arm joints on ``q``'s trunk,
    as a share of 1 puts them). A point on a line moves as smoothly as the line's two ends do, wherever
    the two arms are. The rotation path runs here without its going back to the shorter way round
    (``long_way_deg=None``: the wrist no longer depends on it, and a reset would flip the bones' twist,
    which the solve keeps, in one frame: a forearm's skin wrung through the body); the elbow keeps that
    path's swivel about the shoulder → wrist axis (its elbow is the hint: a straight line between two
    elbows far apart runs through the body), with ``swivel_sigma`` its swivel angle low-passed over that
    many frames (:func:`smooth_swivel_angle`; faded in over shares 0 → :data:`SWIVEL_FADE_SHARE`).
    Exact at the ends: a share of 0 gives ``q``, 1 gives ``q_copy`` (the solve leaves an arm at its
    goals as it is; with ``swivel_sigma`` a share of 1 gives Copy's wrists, the elbows' swivel
    low-passed). ``straight_hint_cm``: where the path's elbow lies within
    this many cm of the shoulder → wrist-goal axis (a straight arm, whose bend towards a nearer goal the
    hint's short across part points anywhere: an elbow 12–16 cm off for one frame of a wave), ``q``'s
    own elbow's across part is added to the hint, by ``1 − across / straight_hint_cm``. ``soft_reach``:
    :func:`two_bone`'s.
    (B, T, 22, 6) rotations, ``share`` (B, T, 2) -> (B, T, 22, 6)."""
    start = arms_toward_copy_continuous(q, q_copy, share, long_way_deg=None)  # the bones' twist unbroken
    g_rot, g_pos = root_free_pose(start, offsets)
    ones = torch.ones_like(share)  # Copy's arms on q's trunk: what a share of 1 gives
    p0, p1 = root_free_pose(q, offsets)[1], root_free_pose(arms_toward_copy(q, q_copy, ones), offsets)[1]
    goals, hints = [], []
    for i, side in enumerate(SIDES):
        jA, jF, jH = (JOINT_INDEX[f"{side}{n}"] for n in ("Arm", "ForeArm", "Hand"))
        goals.append(g_pos[:, :, jA] + torch.lerp(p0[:, :, jH] - p0[:, :, jA], p1[:, :, jH] - p1[:, :, jA],
                                                  share[:, :, i, None]))
        hints.append(g_pos[:, :, jF])
    goals, hints = torch.stack(goals, 2), torch.stack(hints, 2)
    if straight_hint_cm:  # a path elbow on the axis points the bend anywhere: q's own elbow fills in
        S, u, along, across = _swivel_parts(g_pos, goals, hints)
        ref = torch.stack([p0[:, :, JOINT_INDEX[f"{side}ForeArm"]] - p0[:, :, JOINT_INDEX[f"{side}Arm"]]
                           for side in SIDES], 2)
        ref = ref - (ref * u).sum(-1, keepdim=True) * u
        k = (1.0 - across.norm(dim=-1, keepdim=True) / float(straight_hint_cm)).clamp(0.0, 1.0)
        hints = S + along + across + k * ref
    if swivel_sigma:
        fade = (share / SWIVEL_FADE_SHARE).clamp(0.0, 1.0)[..., None]  # (B, T, 2, 1)
        hints = torch.lerp(hints, smooth_swivel_angle(g_pos, goals, hints, float(swivel_sigma)), fade)
    R = solve_arms(rotation_6d_to_matrix(start), g_rot, g_pos, goals, hints, soft_reach)
    return matrix_to_6d(R)


def arms_toward_copy(q, q_copy, share):
    """(B, T, 22, 6) rotations with each side's arm joints (shoulder, upper arm, forearm, hand) moved back
    towards Copy's ``q_copy`` (B, T, 22, 6) by ``share`` (B, T, 2) per side (0: ``q``, 1: ``q_copy``),
    linearly in 6D (the 6D-to-matrix map re-orthonormalises); every other joint is ``q``'s. Exact at the
    ends: a share of 0 gives ``q``, 1 gives ``q_copy`` bit for bit (``torch.lerp``)."""
    weight = torch.zeros(q.shape[:3] + (1,), dtype=q.dtype, device=q.device)
    for i, side in enumerate(SIDES):
        for name in ARM_CHAIN:
            weight[:, :, JOINT_INDEX[f"{side}{name}"], 0] = share[:, :, i]
    return torch.lerp(q, q_copy, weight)


def arm_sample_depths(R, root, tgt: dict, rows, weights, n_arm: int, sdf, rest) -> torch.Tensor:
    """(T, n_arm) how deep (cm, 0 outside) each arm sample is inside the target's body (batch of one;
    arguments as :func:`arm_sink_depths`)."""
    from ..kinematics import skinning_transforms

    def depths(a: int, b: int):
        fk = forward_kinematics(R[:, a:b], root[:, a:b], tgt["offsets"][:, None], CANONICAL_PARENTS)
        posed = pose_sensors(rows[:, :n_arm], weights[:, :n_arm], R[:, a:b], root[:, a:b], tgt["offsets"],
                             CANONICAL_PARENTS, frames=False, global_transforms=fk)
        A_R, A_t = skinning_transforms(*fk, rest[:, None])
        return sdf.push_depths(posed[0, :, :, 0], A_R[0], A_t[0], 0.0)[0]  # (b - a, n_arm)

    return torch.cat(map_frame_ranges(depths, R.shape[1]), 0)


def side_sink(depth: torch.Tensor, seg, inside_share: bool = False) -> torch.Tensor:
    """(T, n_arm) :func:`arm_sample_depths` -> (1, T, 2) each side's mean depth (cm), or with
    ``inside_share`` its share of samples inside (``seg``: :func:`arm_sample_segments`' segments)."""
    if inside_share:
        depth = (depth > 0).to(depth.dtype)
    side = torch.stack([(seg // 2) == i for i in range(len(SIDES))], 0).to(depth.dtype)  # (2, n_arm)
    return (depth @ side.T / side.sum(-1).clamp(min=1.0))[None]


def arm_sink_depths(R, root, tgt: dict, rows, weights, n_arm: int, seg, sdf, rest, inside_share: bool = False
                    ) -> torch.Tensor:
    """(B, T, 2) each side's mean depth (cm, 0 outside) of the arm samples inside the target's body; with
    ``inside_share``, the share of those samples inside it instead (0 to 1).

    Args:
        R: (B, T, 22, 3, 3) local rotations; root: (B, T, 3) cm; tgt: the target's bank entries (B = 1);
        rows, weights: (B, P, 4, 3), (B, P, 22) the surface samples, the first ``n_arm`` on the arms;
        seg: (n_arm,) :func:`arm_sample_segments`' segments (side = segment // 2); sdf: the target's
        :class:`~meshret.body_sdf.BodySDF`; rest: (B, 22, 3) rest joint positions.
    """
    return side_sink(arm_sample_depths(R, root, tgt, rows, weights, n_arm, sdf, rest), seg, inside_share)


def excess_share(depth, ref_depth, seg, limit: float) -> torch.Tensor:
    """(1, T, 2) in [0, 1]: the excess of :func:`side_sink` of ``depth`` over that of ``ref_depth`` (both
    (T, n_arm) :func:`arm_sample_depths`), divided by ``limit`` (1 at and beyond it, 0 where no deeper)."""
    excess = side_sink(depth, seg) - side_sink(ref_depth, seg)
    return (excess / max(float(limit), 1e-6)).clamp(0.0, 1.0)


def sink_back_share(R, R_ref, root, tgt: dict, rows, weights, n_arm: int, seg, sdf, rest, limit: float) -> torch.Tensor:
    """(B, T, 2) in [0, 1]: how far each side's arm goes back to ``R_ref``'s, the excess of its
    :func:`arm_sink_depths` (mean depth, cm) over ``R_ref``'s, divided by ``limit`` (1 at and beyond it,
    0 where ``R`` sinks no deeper). Arguments as
    :func:`arm_sink_depths`; ``R`` and ``R_ref`` (B, T, 22, 3, 3) on the same frames as ``root``."""
    geo = (tgt, rows, weights, n_arm, sdf, rest)
    return excess_share(arm_sample_depths(R, root, *geo), arm_sample_depths(R_ref, root, *geo), seg, limit)


def place_arms(q, root, src: dict, tgt: dict, posed_src, layout, samples, opts: PlacementOptions | None = None,
               sdf=None, q_copy=None):
    """The network's rotations with the arms placed (see the module docstring).

    Args:
        q: (B, T, 22, 6) the network's local rotations on the target; root: (B, T, 3) cm.
        src, tgt: character geometry dicts (a :class:`~meshret.bank.CharacterBank` selection): ``sensors``
            (B, S, 4, 3), ``sensor_weights`` (B, S, 22), ``sensor_valid`` (B, S), ``offsets`` (B, 22, 3),
            ``arm_radius`` (B,).
        posed_src: (B, T, S, 4, 3) the source's posed sensors, or (B, T', S, 4, 3) on the frames
            ``every_nth_frame(T, opts.stride)`` alone (the only ones read; posing the others is waste).
        layout: the sensor layout (its contact groups and bone names).
        samples: ``(rows (B, P, 4, 3), weights (B, P, 22), n_arm)`` the targets' surface samples, or None
            (no push-out). With ``sdf`` every item of the batch is the same target (a clip's windows);
            without, each item reads its own row (a training batch of many targets).
        opts: :class:`PlacementOptions`.
        sdf: the target's :class:`~meshret.body_sdf.BodySDF` (batch of one), or None: the push-out reads
            the body samples' tangent planes instead.
        q_copy: (B, T, 22, 6) Copy's rotations (the source's local ones), read by ``copy_near_contacts`` and
            ``sink_guard``.

    Returns:
        (B, T, 22, 6) local rotations.
    """
    opts = opts or PlacementOptions()
    if opts.residual_sigma and q_copy is not None:  # the network's residual without its frame-to-frame roughness
        moved = (q != q_copy).flatten(-1).any(-1).any(1, keepdim=True)[..., None]  # (B, 1, 22, 1) joints it moves
        q = torch.where(moved, smooth_correction(q_copy, q, float(opts.residual_sigma)), q_copy)
    hands, body = layout.contact_groups()
    sides = hand_sensor_sides(layout.coords(), layout.bones, hands)
    R = rotation_6d_to_matrix(q)
    offs = tgt["offsets"][:, None]
    seg = frac = None
    if samples is not None and opts.push:
        rows, weights, n_arm = samples
        if sdf is not None:  # one target (see Args): (P,)
            seg, frac = arm_sample_segments(weights[0], rows[0], tgt["offsets"][0], n_arm)
        else:  # each item its own target: (B, P); the segments follow the rest pose, no gradient through them
            seg, frac = arm_sample_segments(weights.detach(), rows.detach(), tgt["offsets"].detach(), n_arm)
    rest = None
    if seg is not None and sdf is not None:
        from ..kinematics import skinning_transforms
        from ..sensors.fk import rest_positions_from_offsets

        rest = rest_positions_from_offsets(tgt["offsets"], CANONICAL_PARENTS)
    B, T = q.shape[:2]
    # the displacements are low-passed over ``sigma`` frames: they are computed on every ``stride``-th
    # frame (and the last) and interpolated, the solve runs on every frame
    idx = every_nth_frame(T, opts.stride)
    strided = len(idx) < T
    if posed_src.shape[1] not in (T, len(idx)):
        raise ValueError(f"place_arms: posed_src has {posed_src.shape[1]} frames; expected {T} (every frame) or "
                         f"{len(idx)} (every {opts.stride}th)")
    posed_src_s = posed_src[:, idx] if strided and posed_src.shape[1] == T else posed_src
    root_s = root[:, idx] if strided else root
    src_contacts = None  # the source's side of each hand's contacts: the same in every pass
    if opts.contact and opts.contact_passes > 0:
        src_contacts = [source_contacts(posed_src_s, k.to(q.device), body.to(q.device), src["arm_radius"], opts.reach,
                                        src["sensor_valid"], tgt["sensor_valid"]) for k in sides]
    if opts.copy_near_contacts and q_copy is not None and src_contacts is not None:
        near = torch.stack([c.alpha for c in src_contacts], 2)  # (B, T', 2) the source hands' contact strength
        near = gaussian_smooth(interpolate_frames(near, idx, T) if strided else near, opts.sigma)
        R = rotation_6d_to_matrix(arms_toward_copy(q, q_copy, float(opts.copy_near_contacts) * near))
    for n_pass in range(max(1, int(opts.passes))):
        g_rot, g_pos = (torch.cat(x, 1) for x in zip(*map_frame_ranges(
            lambda a, b, R=R: forward_kinematics(R[:, a:b], root[:, a:b], offs, CANONICAL_PARENTS), T)))
        R_s = R[:, idx] if strided else R
        fk_s = (g_rot[:, idx], g_pos[:, idx]) if strided else (g_rot, g_pos)  # what pose_sensors would recompute
        wrist = torch.zeros(B, T, 2, 3, dtype=R.dtype)
        elbow = torch.zeros(B, T, 2, 3, dtype=R.dtype)
        if n_pass == 0:
            alpha = torch.zeros(B, T, 2, dtype=R.dtype)
        contact = torch.zeros(B, T, 2, 3, dtype=R.dtype)
        if opts.contact and n_pass < opts.contact_passes:
            posed_tgt = pose_sensors(tgt["sensors"], tgt["sensor_weights"], R_s, root_s, tgt["offsets"], CANONICAL_PARENTS,
                                     global_transforms=fk_s)
            per_side = [contact_displacement(posed_src_s, posed_tgt, k.to(q.device), body.to(q.device),
                                             src["arm_radius"], tgt["arm_radius"], opts.reach,
                                             src["sensor_valid"], tgt["sensor_valid"], opts.contact_margin,
                                             opts.mirror, c)
                        for k, c in zip(sides, src_contacts)]
            # stacked, not written into slices: the stage is differentiable (meshret.nets.placed trains
            # through it) and autograd refuses tensors changed in place after use
            contact = torch.stack([d * al[..., None] for d, al in per_side], 2)
            alpha = torch.stack([al for _, al in per_side], 2)
            if strided:
                contact, alpha = interpolate_frames(contact, idx, T), interpolate_frames(alpha, idx, T)
            alpha, contact = hold_peaks(alpha, contact, opts.contact_hold)
            wrist = wrist + contact
        if seg is not None:
            if sdf is not None:  # one clip's target: frame by frame, the frames split over threads
                def grid_push(a: int, b: int, fk_s=fk_s, R_s=R_s):
                    fk_ab = (fk_s[0][:, a:b], fk_s[1][:, a:b])
                    # with a distance grid only the arm samples' positions are read
                    posed = pose_sensors(rows[:, :n_arm], weights[:, :n_arm], R_s[:, a:b], root_s[:, a:b],
                                         tgt["offsets"], CANONICAL_PARENTS, frames=False, global_transforms=fk_ab)
                    A_R, A_t = skinning_transforms(*fk_ab, rest[:, None])
                    return segment_displacements(*sdf_pushes(posed[:, :, :, 0], sdf, A_R, A_t, opts.margin), seg, frac)

                pieces = map_frame_ranges(grid_push, R_s.shape[1])
                e_push, w_push = (torch.cat([piece[i] for piece in pieces], 1) for i in (0, 1))
            else:  # the body samples' tangent planes need their normals
                posed = pose_sensors(rows, weights, R_s, root_s, tgt["offsets"], CANONICAL_PARENTS, global_transforms=fk_s)
                e_push, w_push = push_displacement(posed[:, :, :n_arm, 0], seg, frac, posed[:, :, n_arm:, 0],
                                                   posed[:, :, n_arm:, 1], tgt["arm_radius"], opts.margin,
                                                   opts.push_reach)
            r = opts.max_push * tgt["arm_radius"].reshape(-1, 1, 1, 1)
            e_push = e_push * (r / e_push.norm(dim=-1, keepdim=True).clamp(min=1e-6)).clamp(max=1.0)
            w_push = w_push * (r / w_push.norm(dim=-1, keepdim=True).clamp(min=1e-6)).clamp(max=1.0)
            if strided:
                e_push, w_push = interpolate_frames(e_push, idx, T), interpolate_frames(w_push, idx, T)
            elbow = elbow + e_push
            wrist = wrist + (1.0 - (1.0 - opts.contact_push) * alpha[..., None]) * w_push
        wrist, elbow = gaussian_smooth(wrist, opts.sigma), gaussian_smooth(elbow, opts.sigma)
        contact = gaussian_smooth(contact, opts.sigma)
        if n_pass < opts.contact_passes:
            alpha = gaussian_smooth(alpha, opts.sigma)
        moves = (wrist, elbow, contact, alpha[..., None])
        # the goals over the whole clip (the swivel's low-pass reads neighbouring frames), the solve by ranges
        goal, hint = _pass_targets(g_pos, *moves)
        if opts.swivel_sigma:
            hint = smooth_swivel(g_pos, goal, hint, float(opts.swivel_sigma))
        R = torch.cat(map_frame_ranges(lambda a, b, R=R, g_rot=g_rot, g_pos=g_pos, goal=goal, hint=hint: solve_arms(
            R[:, a:b], g_rot[:, a:b], g_pos[:, a:b], goal[:, a:b], hint[:, a:b], opts.soft_reach), T), 1)
    on = (lambda x: x[:, idx]) if strided else (lambda x: x)
    guard = opts.sink_guard is not None
    if q_copy is not None and seg is not None and rest is not None and (guard or opts.sink_share_search is not None):
        geo = (tgt, rows, weights, n_arm, sdf, rest)
        copy_depth = arm_sample_depths(on(rotation_6d_to_matrix(q_copy)), on(root), *geo)  # read by both steps
        if guard:
            depth = arm_sample_depths(on(R), on(root), *geo)
            # (B, T', 2) per side and frame
            share = share_over_clip(excess_share(depth, copy_depth, seg, float(opts.sink_guard)), idx, T, opts)
            R = rotation_6d_to_matrix(arms_toward_copy(matrix_to_6d(R), q_copy, share))
        if opts.sink_share_search is not None:
            share = sink_search_share(on(matrix_to_6d(R)), on(q_copy), on(root), tgt, rows, weights, n_arm, seg,
                                      sdf, rest, float(opts.sink_share_search), int(opts.sink_steps), copy_depth)
            share = share_over_clip(share, idx, T, opts)
            R = rotation_6d_to_matrix(arms_toward_copy(matrix_to_6d(R), q_copy, share))
    if opts.direction_search is not None and q_copy is not None:
        share = direction_search_share(on(matrix_to_6d(R)), on(q_copy), src["offsets"], tgt["offsets"],
                                       float(opts.direction_search), int(opts.sink_steps),
                                       bool(opts.position_blend))
        share = share_over_clip(share, idx, T, opts)
        if opts.direction_spares_contacts:  # a hand held on a source contact stays where the contact put it
            share = share * (1.0 - float(opts.direction_spares_contacts) * alpha.clamp(0.0, 1.0))
        if opts.position_blend:
            R = rotation_6d_to_matrix(arms_toward_copy_positions(matrix_to_6d(R), q_copy, share, tgt["offsets"],
                                                                 opts.swivel_sigma, opts.straight_hint,
                                                                 opts.soft_reach))
        else:
            blend = arms_toward_copy_continuous if opts.continuous_blend else arms_toward_copy
            R = rotation_6d_to_matrix(blend(matrix_to_6d(R), q_copy, share))
    return matrix_to_6d(R)


def root_free_pose(q, offsets):
    """(B, T, 22, 6) local rotations on a skeleton of (B, 22, 3) offsets (cm) -> the global rotations
    (B, T, 22, 3, 3) and positions (B, T, 22, 3) with the root at the origin (what the hand directions read)."""
    return forward_kinematics(rotation_6d_to_matrix(q), q.new_zeros(q.shape[:2] + (3,)), offsets[:, None],
                              CANONICAL_PARENTS)


def direction_score(vectors: torch.Tensor, source_vectors: torch.Tensor) -> torch.Tensor:
    """(B, T, 3, 3) hand vectors and the source's -> (B, T) the mean cosine of the three with the source's
    (the hand-direction cosine of one frame)."""
    return F.cosine_similarity(vectors, source_vectors, dim=-1, eps=1e-6).mean(-1)


def _hands_at_levels(q, q_copy, g_rot, g_pos, offsets, levels, copy_pos=None) -> torch.Tensor:
    """(2, L, B, T, 3) each hand's position (root-free, cm) with its arm moved ``levels`` (L,) of the way
    to Copy's (:func:`arms_toward_copy`, one side at a time): only the four arm joints are re-posed, from
    the fixed global transform of the shoulder's parent (``g_rot``, ``g_pos``: the pose ``q``'s). With
    ``copy_pos`` (B, T, 22, 3), the root-free joint positions of Copy's arms on ``q``'s trunk, the hand
    lies on the straight line from ``q``'s to Copy's measured from the shoulder instead
    (:func:`arms_toward_copy_positions`)."""
    out = []
    w = levels.to(q.dtype).reshape(-1, 1, 1, 1, 1)
    for side in SIDES:
        idx = [JOINT_INDEX[f"{side}{n}"] for n in ARM_CHAIN]
        parent = CANONICAL_PARENTS[idx[0]]
        R = rotation_6d_to_matrix(torch.lerp(q[:, :, idx][None], q_copy[:, :, idx][None], w))  # (L, B, T, 4, 3, 3)
        G, x = g_rot[None, :, :, parent], g_pos[None, :, :, parent]
        for i, j in enumerate(idx):
            x = x + (G @ offsets[None, :, None, j, :, None])[..., 0]
            if copy_pos is not None and i == 1:  # x is the shoulder: the hand on the line from it
                jA, jH = idx[1], idx[3]
                x = x + torch.lerp(g_pos[:, :, jH] - g_pos[:, :, jA], copy_pos[:, :, jH] - copy_pos[:, :, jA],
                                   w[..., 0])
                break
            G = G @ R[..., i, :, :]
        out.append(x)
    return torch.stack(out)


def direction_search_share(q, q_copy, src_offsets, tgt_offsets, tolerance: float, steps: int,
                           positions: bool = False) -> torch.Tensor:
    """(B, T, 2): per frame the shares ``(left, right)``, each of ``0, 1/steps, …, 1``, of the way from ``q``
    to Copy's ``q_copy`` (:func:`arms_toward_copy`) with the least sum (then the least larger one) at which
    the frame's hand directions (:func:`direction_score` against the source's, ``q_copy`` on
    ``src_offsets``) are at most ``tolerance`` below Copy's on the target; (1, 1) where none is; (0, 0)
    where ``q`` is. The pair is searched together because the hand → hand vector reads both arms.
    ``positions``: the candidate shares are scored on :func:`arms_toward_copy_positions`' hands instead.
    ``q``, ``q_copy``: (B, T, 22, 6); offsets (B, 22, 3) cm."""
    v_src = hand_vectors(root_free_pose(q_copy, src_offsets)[1])
    bar = direction_score(hand_vectors(root_free_pose(q_copy, tgt_offsets)[1]), v_src) - tolerance
    g_rot, g_pos = root_free_pose(q, tgt_offsets)
    ok = direction_score(hand_vectors(g_pos), v_src) >= bar
    share = torch.zeros(q.shape[:2] + (len(SIDES),), dtype=q.dtype, device=q.device)
    need = (~ok).any(0).nonzero()[:, 0]  # the frames where the hands point away
    if len(need) == 0:
        return share
    q_n, c_n, v_n, bar_n = q[:, need], q_copy[:, need], v_src[:, need], bar[:, need]
    n = max(int(steps), 1)
    levels = torch.arange(n + 1, dtype=q.dtype, device=q.device) / n
    g_rot, g_pos = g_rot[:, need], g_pos[:, need]
    head = g_pos[:, :, JOINT_INDEX["Head"]]
    copy_pos = None  # Copy's arms on q's trunk (what a share of 1 gives)
    if positions:
        copy_pos = root_free_pose(arms_toward_copy(q_n, c_n, q_n.new_ones(q_n.shape[:2] + (len(SIDES),))),
                                  tgt_offsets)[1]
    hands = _hands_at_levels(q_n, c_n, g_rot, g_pos, tgt_offsets, levels, copy_pos)  # (2, L, B, t, 3)
    left, right = hands[0][:, None], hands[1][None]  # (L, 1, ...) and (1, L, ...): every pair of levels
    # metrics.posture.hand_vectors' three vectors, for every pair of levels at once
    vectors = torch.stack(torch.broadcast_tensors(head - left, head - right, right - left), -2)  # (L, L, B, t, 3, 3)
    clear = direction_score(vectors, v_n) >= bar_n  # (L, L, B, t)
    order = sorted(((a, b) for a in range(n + 1) for b in range(n + 1) if a + b > 0),
                   key=lambda ab: (ab[0] + ab[1], max(ab)))[:-1]  # (n, n) is Copy: the fallback
    found = torch.ones(bar_n.shape + (len(SIDES),), dtype=q.dtype, device=q.device)
    open_ = ~ok[:, need]
    for a, b in order:  # the first clear pair in the order wins
        hit = open_ & clear[a, b]
        found = torch.where(hit[..., None], torch.stack([levels[a], levels[b]]).expand_as(found), found)
        open_ = open_ & ~hit
    share[:, need] = torch.where(ok[:, need][..., None], torch.zeros_like(found), found)
    return share


def smooth_correction(q_in: torch.Tensor, q_out: torch.Tensor, sigma: float | None) -> torch.Tensor:
    """(B, T, 22, 6) the incoming and the placed rotations -> the placed ones with their change from the
    incoming low-passed over T (``q_in + gaussian_smooth(q_out − q_in, sigma)`` in 6D, re-orthonormalised);
    ``q_out`` as it is (bit for bit) for ``sigma`` None or 0. (The rotation ``R_out R_inᵀ`` low-passed
    instead was tried: on a fast punch it put more jitter on the hand, 1.08× Copy's against 1.06×.)"""
    if not sigma:
        return q_out
    return matrix_to_6d(rotation_6d_to_matrix(q_in + gaussian_smooth(q_out - q_in, float(sigma))))


def sink_search_share(q, q_copy, root, tgt: dict, rows, weights, n_arm: int, seg, sdf, rest, tolerance: float,
                      steps: int, copy_depth: torch.Tensor | None = None) -> torch.Tensor:
    """(B, T, 2): per side and frame the least share ``k / steps`` (k = 0..steps) of the way from ``q`` to
    Copy's ``q_copy`` (:func:`arms_toward_copy`) at which the arm's share of samples inside the body
    (:func:`arm_sink_depths` with ``inside_share``) exceeds Copy's by at most ``tolerance`` (1 where no
    share does). ``q``, ``q_copy``: (B, T, 22, 6); ``copy_depth``: Copy's (T, n_arm)
    :func:`arm_sample_depths` if the caller has it; the other arguments as :func:`arm_sink_depths`."""
    def inside(x, r):
        return arm_sink_depths(rotation_6d_to_matrix(x), r, tgt, rows, weights, n_arm, seg, sdf, rest, True)

    bar = (inside(q_copy, root) if copy_depth is None else side_sink(copy_depth, seg, True)) + tolerance
    ok = inside(q, root) <= bar
    share = torch.zeros(q.shape[:2] + (len(SIDES),), dtype=q.dtype, device=q.device)
    need = (~ok).any(-1).any(0).nonzero()[:, 0]  # the frames where an arm is deeper than the bar
    if len(need) == 0:
        return share
    q_n, c_n, r_n, bar_n = q[:, need], q_copy[:, need], root[:, need], bar[:, need]
    found = torch.where(ok[:, need], torch.zeros_like(bar_n), torch.ones_like(bar_n))
    for k in range(steps - 1, 0, -1):  # from the nearest to Copy back to q: the least share that is clear
        s = k / max(steps, 1)
        clear = inside(arms_toward_copy(q_n, c_n, torch.full_like(bar_n, s)), r_n) <= bar_n
        found = torch.where(clear & ~ok[:, need], torch.full_like(found, s), found)
    share[:, need] = found
    return share


def _pass_targets(g_pos, wrist, elbow, contact, alpha):
    """One pass's wrist goals and elbow hints (:func:`place_arms`): (B, t, 22, 3) global positions, (B, t, 2, 3)
    smoothed displacements and (B, t, 2, 1) contact strengths -> ``(goal, hint)`` (B, t, 2, 3) cm for
    :func:`solve_arms`."""
    S = torch.stack([g_pos[:, :, JOINT_INDEX[f"{s}Arm"]] for s in SIDES], 2)
    W = torch.stack([g_pos[:, :, JOINT_INDEX[f"{s}Hand"]] for s in SIDES], 2)
    E = torch.stack([g_pos[:, :, JOINT_INDEX[f"{s}ForeArm"]] for s in SIDES], 2)
    # the upper arm's push turns the whole arm about the shoulder (abduction), the wrist's moves the
    # hand from there; a held contact keeps its own goal
    turn = shortest_arc_rotation(F.normalize(E - S, dim=-1), F.normalize(E + elbow - S, dim=-1))
    E1 = S + (turn @ (E - S)[..., None])[..., 0]
    W1 = S + (turn @ (W - S)[..., None])[..., 0]
    goal = W1 + (1.0 - alpha) * (wrist - contact) + alpha * (W + wrist - W1)
    return goal, E1


def _swivel_parts(g_pos, goal, hint):
    """The shoulders (B, T, 2, 3), the unit shoulder → wrist-goal axes, and each hint's offset from its
    shoulder split into its part along that axis and its part across it (cm), per side (left, right)."""
    S = torch.stack([g_pos[:, :, JOINT_INDEX[f"{s}Arm"]] for s in SIDES], 2)
    u = F.normalize(goal - S, dim=-1)
    pole = hint - S
    along = (pole * u).sum(-1, keepdim=True) * u
    return S, u, along, pole - along


def smooth_swivel_angle(g_pos, goal, hint, sigma: float):
    """Elbow hints (B, T, 2, 3) turned about the shoulder → wrist-goal axis so that their swivel *angle*
    is low-passed over T with a Gaussian of ``sigma`` frames (the across-axis length kept).

    :func:`smooth_swivel` averages the across-axis vectors: where the elbow swaps to the other side of
    the axis in one frame (the rotation path going back the shorter way) their mean passes through
    nearly nothing and the elbow points wherever is left, into the belly for a frame. Here each frame's
    turn from the previous frame's direction (about the current axis, in (−π, π]) is summed into an
    angle, the angle is low-passed, and each frame's hint is turned by the difference: a swap becomes a
    swing round the axis over a few frames at the elbow's full offset. Frames whose across part is under
    1 cm (a straight arm or a hint on the axis) add no turn.

    Args:
        g_pos: (B, T, 22, 3) global joint positions, cm; goal, hint: (B, T, 2, 3) per side (left, right).
    """
    S, u, along, across = _swivel_parts(g_pos, goal, hint)
    length = across.norm(dim=-1, keepdim=True)
    a = across / length.clamp(min=1e-6)
    prev = torch.cat([a[:, :1], a[:, :-1]], 1)
    prev = prev - (prev * u).sum(-1, keepdim=True) * u
    turn = torch.atan2((u * torch.linalg.cross(prev, a, dim=-1)).sum(-1), (prev * a).sum(-1))  # (B, T, 2)
    steady = (length[..., 0] >= 1.0) & (torch.cat([length[:, :1], length[:, :-1]], 1)[..., 0] >= 1.0)
    angle = torch.where(steady, turn, torch.zeros_like(turn)).cumsum(1)
    c = (gaussian_smooth(angle, float(sigma)) - angle)[..., None]
    turned = a * torch.cos(c) + torch.linalg.cross(u, a, dim=-1) * torch.sin(c)
    return S + turned * length + along


def smooth_swivel(g_pos, goal, hint, sigma: float):
    """Elbow hints (B, T, 2, 3) whose swivel about the shoulder → wrist-goal axis is low-passed over T.

    :func:`two_bone` turns the elbow towards the hint's part across that axis; where the hint lies almost
    on the axis (a bent arm whose wrist goal is pulled towards the elbow's side) that part is short and its
    direction swings from one frame to the next: the elbow flips round the axis by tens of centimetres in a
    frame (Bandai's respond, Mousey → Mutant: 21 cm at one frame). Here each frame's across-axis part of
    the hint (cm, so a short one weighs little) is averaged with its neighbours' by a Gaussian of ``sigma``
    frames and put back at the shoulder; its part along the axis does not matter to the solve.

    Args:
        g_pos: (B, T, 22, 3) global joint positions, cm; goal, hint: (B, T, 2, 3) per side (left, right).
    """
    S, _, _, across = _swivel_parts(g_pos, goal, hint)
    return S + gaussian_smooth(across, float(sigma))
