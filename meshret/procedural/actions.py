"""The library of procedural actions, defined in body-relative terms.

An action is a timeline of keyframes. Each keyframe gives a *base pose* (local joint rotations as
rotation vectors in degrees, in the world-aligned rest frame: +X the character's left, +Y up, +Z
forward) and, for contact actions, *hand goals*: where a palm must be, expressed on the performing
character's own body through a semantic surface coordinate (bone, l, φ) — the same coordinates the
sensors use — so the same action means the same contact on every body. The solver
(:mod:`meshret.procedural.solve`) turns goals into arm rotations on each character's mesh, keeping the
arms out of the body (elbow swivel, clavicle, palm pitch); arms without a goal hang as the base
pose says, raised on a body where they would sink into the torso.

Variation parameters (timing, amplitude, style) are drawn from a generator seeded by the action and
the variation index only, never by the character: the same (action, variation) on two bodies is a
ground-truth retargeting pair.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# --- goals -------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SurfaceGoal:
    """Put the palm on the body surface at semantic coordinate (bone, l, φ), ``offset`` cm outside it.

    The palm's outward normal is asked to face the surface (anti-parallel to its normal).
    """

    bone: str
    l: float
    phi: float
    offset: float = 0.3
    pole: tuple[float, float, float] | None = None  # where the elbow points (default: down, out, back)


@dataclass(frozen=True)
class MeetGoal:
    """Both palms meet in front of the body.

    The meeting point is ``anchor`` (a surface coordinate on the torso) moved ``forward`` arm lengths
    along +Z and ``up`` arm lengths along +Y; the palms are ``gap`` cm apart along X and face each other.
    ``fingers_up`` asks the hands to point up (praying) instead of forward (clapping).
    """

    anchor: tuple[str, float, float] = ("Spine2", 0.3, 0.0)
    forward: float = 0.45
    up: float = 0.0
    gap: float = 0.0
    fingers_up: bool = False
    pole: tuple[float, float, float] | None = None


@dataclass
class Keyframe:
    """A pose at time ``t`` (seconds): base rotations (joint -> rotation vector, degrees), hand goals."""

    t: float
    base: dict[str, tuple[float, float, float]]
    goals: dict[str, object] = field(default_factory=dict)  # "left"/"right" -> SurfaceGoal, or "both" -> MeetGoal
    root_drop: float = 0.0  # fraction of the hip height the hips are lowered by


@dataclass
class ActionPlan:
    """A clip to synthesise: keyframes (sorted by time), duration in seconds, the action's name."""

    action: str
    variation: int
    duration: float
    keyframes: list[Keyframe]
    contact: bool
    params: dict = field(default_factory=dict)


# --- base poses --------------------------------------------------------------------------------------


def arms_down(angle: float = 50.0, elbow: float = 12.0, spread: float = 0.0) -> dict:
    """Relaxed arms hanging at ``angle`` degrees below horizontal, elbows bent forward by ``elbow``."""
    return {
        "LeftArm": (0.0, spread, -angle), "RightArm": (0.0, -spread, angle),
        "LeftForeArm": (0.0, -elbow, 0.0), "RightForeArm": (0.0, elbow, 0.0),
    }


def merge(*poses: dict) -> dict:
    out: dict = {}
    for p in poses:
        out.update(p)
    return out


def clavicle(side: str, forward: float = 0.0, up: float = 0.0) -> dict:
    """One clavicle turned ``forward`` (protraction) and ``up`` (elevation), degrees."""
    s = 1.0 if side == "left" else -1.0
    return {f"{side.title()}Shoulder": (0.0, -s * forward, s * up)}


def spine_bend(forward: float = 0.0, side: float = 0.0, twist: float = 0.0) -> dict:
    """Spread a bend (degrees) over the three spine joints: + forward flexes, + side leans right, + twist turns left."""
    f, s, t = forward / 3, side / 3, twist / 3
    return {j: (f, t, -s) for j in ("Spine", "Spine1", "Spine2")}


def _mirror_goal(goal):
    if isinstance(goal, SurfaceGoal):
        bone = goal.bone.replace("Left", "@").replace("Right", "Left").replace("@", "Right")
        return SurfaceGoal(bone, goal.l, (math.pi - goal.phi) % (2 * math.pi) if "Hand" in goal.bone else
                           (2 * math.pi - goal.phi) % (2 * math.pi), goal.offset)
    return goal


# --- the actions -------------------------------------------------------------------------------------

ACTIONS: dict[str, callable] = {}


def action(name: str, contact: bool):
    def deco(fn):
        fn.contact = contact
        ACTIONS[name] = fn
        return fn

    return deco


def _timeline(rng, duration, n_mid):
    """Evenly jittered key times: in, n_mid middle keys, out."""
    t_in = rng.uniform(0.35, 0.6)
    t_out = duration - rng.uniform(0.35, 0.6)
    mids = np.linspace(t_in, t_out, n_mid)
    return [0.0, *mids.tolist(), duration]


def _contact_clip(rng, goals_fn, base_fn, duration, hold_keys=2, approach=6.0, **extra):
    """rest -> approach (goal + approach cm out) -> contact held -> approach -> rest."""
    rest = base_fn(0)
    t_in = rng.uniform(0.45, 0.8)
    t_touch = t_in + rng.uniform(0.25, 0.45)
    t_release = duration - rng.uniform(0.7, 1.0)
    t_out = t_release + rng.uniform(0.25, 0.4)
    keys = [Keyframe(0.0, rest, root_drop=extra.get("root_drop", 0.0))]
    keys.append(Keyframe(t_in, base_fn(1), goals_fn(approach), extra.get("root_drop", 0.0)))
    for t in np.linspace(t_touch, t_release, hold_keys):
        keys.append(Keyframe(float(t), base_fn(2), goals_fn(0.0), extra.get("root_drop", 0.0)))
    keys.append(Keyframe(t_out, base_fn(1), goals_fn(approach), extra.get("root_drop", 0.0)))
    keys.append(Keyframe(duration, rest, root_drop=extra.get("root_drop", 0.0)))
    return keys


def _side(rng):
    return "left" if rng.random() < 0.5 else "right"


@action("clap", contact=True)
def clap(rng, duration):
    forward, up = rng.uniform(0.35, 0.55), rng.uniform(-0.1, 0.15)
    n_claps = int(rng.integers(2, 5))
    gap = rng.uniform(14, 26)
    keys = [Keyframe(0.0, arms_down(rng.uniform(42, 55)))]
    t0, t1 = rng.uniform(0.4, 0.6), duration - rng.uniform(0.4, 0.6)
    times = np.linspace(t0, t1, 2 * n_claps + 1)
    for i, t in enumerate(times):
        g = 0.0 if i % 2 == 1 else gap
        keys.append(Keyframe(float(t), {}, {"both": MeetGoal(forward=forward, up=up, gap=g)}))
    keys.append(Keyframe(duration, arms_down(rng.uniform(42, 55))))
    return keys, {"forward": forward, "up": up, "claps": n_claps}


@action("pray", contact=True)
def pray(rng, duration):
    forward, up = rng.uniform(0.22, 0.32), rng.uniform(0.0, 0.15)
    bow = rng.uniform(0, 12)

    def goals(off):
        return {"both": MeetGoal(forward=forward, up=up, gap=2 * off, fingers_up=True)}

    def base(stage):
        return merge(arms_down(), spine_bend(forward=bow if stage == 2 else 0.0), {"Neck": (bow if stage == 2 else 0, 0, 0)})

    return _contact_clip(rng, goals, base, duration), {"forward": forward, "bow": bow}


@action("hands_on_hips", contact=True)
def hands_on_hips(rng, duration):
    l = rng.uniform(0.2, 0.6)
    lean = rng.uniform(-6, 6)

    def goals(off):
        return {"left": SurfaceGoal("Hips", l, 1.5 * math.pi - 0.2, 0.3 + off),
                "right": SurfaceGoal("Hips", l, 0.5 * math.pi + 0.2, 0.3 + off)}

    def base(stage):
        return merge(arms_down(45, 70), spine_bend(side=lean if stage == 2 else 0))

    return _contact_clip(rng, goals, base, duration), {"l": l, "lean": lean}


@action("hand_on_chest", contact=True)
def hand_on_chest(rng, duration):
    side = _side(rng)
    phi = rng.uniform(-0.1, 0.35)  # + towards the other side: the elbow then clears the flank
    l = rng.uniform(0.1, 0.45)
    bone = "Spine2" if rng.random() < 0.7 else "Spine1"
    phi_side = (-phi if side == "right" else phi) % (2 * math.pi)

    def goals(off):
        return {side: SurfaceGoal(bone, l, phi_side, 0.3 + off)}

    return _contact_clip(rng, goals, lambda s: arms_down(), duration), {"side": side, "phi": phi, "l": l}


@action("arms_crossed", contact=True)
def arms_crossed(rng, duration):
    """One hand on the other arm's upper arm; that arm's hand tucked against the chest under it."""
    over = _side(rng)  # the hand on the other arm
    under = "right" if over == "left" else "left"
    l = rng.uniform(0.45, 0.75)  # along the other upper arm
    l_tuck = rng.uniform(0.15, 0.4)
    s = 1 if over == "left" else -1
    phi_tuck = (-s * 0.3 * math.pi) % (2 * math.pi)  # the front of the chest, on the over arm's side
    phi_arm = 0.25 * math.pi if under == "left" else 1.75 * math.pi  # the front and outer side of the arm

    def goals(off):  # the tucked hand first: the other hand's goal moves with that arm
        return {under: SurfaceGoal("Spine2", l_tuck, phi_tuck, 0.3 + off),
                over: SurfaceGoal(f"{under.title()}Arm", l, phi_arm, 0.3 + off)}

    def base(stage):
        return arms_down(55, 90) if stage else arms_down(50, 12)

    return _contact_clip(rng, goals, base, duration, approach=2.0), {"over": over, "l": l, "l_tuck": l_tuck}


@action("scratch_head", contact=True)
def scratch_head(rng, duration):
    side = _side(rng)
    l = rng.uniform(0.45, 0.75)
    phi0 = 0.5 * math.pi if side == "right" else 1.5 * math.pi
    amp = rng.uniform(0.1, 0.25)
    keys = _contact_clip(rng, lambda off: {side: SurfaceGoal("Head", l, phi0, 0.3 + off)},
                         lambda s: merge(arms_down(), {"Neck": (0, 0, (6 if side == "left" else -6) * (s == 2))}),
                         duration, hold_keys=5)
    for i, k in enumerate(keys):  # scratch: the contact point slides along the head while held
        for s, g in list(k.goals.items()):
            if isinstance(g, SurfaceGoal) and g.offset < 1.0:
                k.goals[s] = SurfaceGoal(g.bone, g.l, g.phi + amp * (1 if i % 2 else -1), g.offset)
    return keys, {"side": side, "l": l, "amp": amp}


@action("hands_on_knees", contact=True)
def hands_on_knees(rng, duration):
    tilt = rng.uniform(30, 42)  # pelvis tilt (the thighs keep their direction)
    bend = rng.uniform(12, 22)  # extra spine flexion
    knee = rng.uniform(28, 40)
    l = rng.uniform(0.7, 0.85)

    def goals(off):
        return {"left": SurfaceGoal("LeftUpLeg", l, 0.0, 0.3 + off), "right": SurfaceGoal("RightUpLeg", l, 0.0, 0.3 + off)}

    def base(stage):
        k, t, b = (knee, tilt, bend) if stage else (0.0, 0.0, 0.0)
        if stage == 1:
            k, t, b = 0.7 * k, 0.7 * t, 0.7 * b
        return merge(arms_down(), spine_bend(forward=b), {"Neck": (-0.5 * t, 0, 0)},
                     {"Hips": (t, 0, 0), "LeftUpLeg": (-(k + t), 0, 0), "RightUpLeg": (-(k + t), 0, 0),
                      "LeftLeg": (2 * k, 0, 0), "RightLeg": (2 * k, 0, 0), "LeftFoot": (-k, 0, 0), "RightFoot": (-k, 0, 0)})

    return _contact_clip(rng, goals, base, duration), {"tilt": tilt, "bend": bend, "knee": knee, "l": l}


@action("touch_shoulder", contact=True)
def touch_shoulder(rng, duration):
    side = _side(rng)  # the hand that reaches across
    l = rng.uniform(0.5, 0.85)
    target = "LeftShoulder" if side == "right" else "RightShoulder"
    phi = rng.uniform(0.05, 0.3) * math.pi  # the front and top of the shoulder
    phi = phi if target == "LeftShoulder" else (2 * math.pi - phi) % (2 * math.pi)

    def base(stage):  # reaching across the body brings the shoulder forward
        return merge(arms_down(), clavicle(side, 25.0, 5.0) if stage else {})

    keys = _contact_clip(rng, lambda off: {side: SurfaceGoal(target, l, phi, 0.3 + off)}, base, duration, approach=3.0)
    return keys, {"side": side, "l": l}


@action("hands_behind_head", contact=True)
def hands_behind_head(rng, duration):
    l = rng.uniform(0.3, 0.6)
    spread = rng.uniform(0.35, 0.6)

    def goals(off):
        return {"left": SurfaceGoal("Head", l, math.pi + spread, 0.3 + off), "right": SurfaceGoal("Head", l, math.pi - spread, 0.3 + off)}

    def base(stage):
        return arms_down(-10 if stage else 50, 120 if stage else 12)

    return _contact_clip(rng, goals, base, duration), {"l": l}


@action("wave", contact=False)
def wave(rng, duration):
    side = _side(rng)
    s = 1 if side == "left" else -1
    raise_ = rng.uniform(-40, -15)
    amp, n = rng.uniform(15, 30), int(rng.integers(3, 7))
    rest = arms_down()
    keys = [Keyframe(0.0, rest)]
    times = np.linspace(rng.uniform(0.4, 0.7), duration - rng.uniform(0.4, 0.7), n + 2)
    for i, t in enumerate(times):
        wob = 0 if i in (0, len(times) - 1) else amp * (1 if i % 2 else -1)
        pose = dict(rest)
        pose[f"{side.title()}Arm"] = (0.0, 0.0, -s * raise_)
        pose[f"{side.title()}ForeArm"] = (0.0, 0.0, s * (80 + wob))
        keys.append(Keyframe(float(t), pose))
    keys.append(Keyframe(duration, rest))
    return keys, {"side": side, "amp": amp, "waves": n}


@action("walk_in_place", contact=False)
def walk_in_place(rng, duration):
    lift, swing = rng.uniform(25, 50), rng.uniform(10, 25)
    steps = max(2, int(duration / rng.uniform(0.45, 0.7)))
    keys = []
    for i, t in enumerate(np.linspace(0, duration, 2 * steps + 1)):
        phase = i % 4  # 0 both down, 1 left up, 2 both down, 3 right up
        pose = arms_down(50, 15)
        if phase in (1, 3):
            leg = "Left" if phase == 1 else "Right"
            pose[f"{leg}UpLeg"] = (-lift, 0, 0)
            pose[f"{leg}Leg"] = (1.6 * lift, 0, 0)
            sgn = 1 if phase == 1 else -1
            pose["LeftArm"] = (sgn * swing, 0, -50)
            pose["RightArm"] = (-sgn * swing, 0, 50)
        keys.append(Keyframe(float(t), pose))
    return keys, {"lift": lift, "steps": steps}


@action("reach", contact=False)
def reach(rng, duration):
    side = _side(rng)
    s = 1 if side == "left" else -1
    up, fwd = rng.uniform(-20, 40), rng.uniform(50, 85)
    rest = arms_down()
    pose = dict(rest)
    pose[f"{side.title()}Arm"] = (0.0, -s * fwd, s * up)
    pose[f"{side.title()}ForeArm"] = (0.0, -s * 5, 0.0)
    t1 = rng.uniform(0.6, 1.0)
    t2 = duration - rng.uniform(0.6, 1.0)
    return [Keyframe(0.0, rest), Keyframe(t1, pose), Keyframe(t2, pose), Keyframe(duration, rest)], {"side": side}


@action("idle", contact=False)
def idle(rng, duration):
    sway = rng.uniform(1, 4)
    n = int(rng.integers(2, 4))
    keys = []
    for i, t in enumerate(np.linspace(0, duration, 2 * n + 1)):
        sgn = 1 if i % 2 else -1
        keys.append(Keyframe(float(t), merge(arms_down(50 + sgn, 12 + 2 * sgn), spine_bend(side=sgn * sway),
                                             {"Head": (0, sgn * 2 * sway, 0)})))
    return keys, {"sway": sway}


def plan(name: str, variation: int, seed: int = 0, duration: tuple[float, float] = (2.0, 4.0)) -> ActionPlan:
    """The plan of one (action, variation): deterministic from the action name, variation and seed."""
    if name not in ACTIONS:
        from ..errors import ConfigError
        from ..registry import near_misses

        raise ConfigError(f"actions: unknown action {name!r}{near_misses(name, ACTIONS)} (actions: {', '.join(ACTIONS)})")
    key = sum(ord(c) * (i + 1) for i, c in enumerate(name))
    rng = np.random.default_rng([seed, key, variation])
    dur = float(rng.uniform(*duration))
    keys, params = ACTIONS[name](rng, dur)
    return ActionPlan(name, variation, dur, sorted(keys, key=lambda k: k.t), ACTIONS[name].contact, params)
