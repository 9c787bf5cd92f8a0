"""Solve procedural actions on a character's own body: hand goals -> arm rotations, exactly, arms out of the body.

Every keyframe with hand goals is solved on the character's own mesh, analytically:

1. The goal's surface point and normal are found on this body through its semantic coordinate
   (bone, l, φ) — the sensor machinery — and posed with the keyframe's base pose (spine, legs).
2. The hand's global orientation is chosen so that the palm's outward normal faces the surface (or
   the other palm) and the fingers continue the forearm within the tangent plane (two fixed-point
   passes), and the wrist target follows from the rest offset of the palm point from the wrist.
3. Two-bone IK (law of cosines) places the elbow in the plane of a pole direction; the upper-arm
   and forearm rotations follow from the bone directions and the bend-plane normal, so the elbow
   only flexes about its hinge.
4. The arm must stay out of the rest of the body, by the penetration measure itself
   (:mod:`meshret.metrics.penetration`: generalized winding numbers of the arm's vertices against
   the body surface without the arms; :meth:`BodyModel.arm_inside`). The elbow's swivel about the
   shoulder-wrist axis is free (the palm stays on its target whatever it is), and so, within
   limits, are the clavicle (the shoulder comes forward to reach across the body) and the palm's
   pitch (the heel lifted, so that the wrist skin, partly skinned to the forearm, stays out of the
   surface under the hand): :func:`solve_arm_clear` searches the swivels of :data:`SWIVELS` for
   each of the :data:`POSTURES` in turn, preferring the goal's pole and the plain posture, until one
   clears the body.

The palm then lands on the target to float precision whenever the target is within reach. The
arms are solved one after the other, each goal found on the pose solved so far, so a goal may sit
on an arm solved before it (arms crossed: one hand on the other arm). An arm without a goal (a
hanging arm) is raised sideways by the least of :data:`LIFTS` that clears the body: a thick torso
or arm hangs further out.
"""

from __future__ import annotations

import math

import roma
import torch

from ..kinematics import forward_kinematics, skin, skinning_transforms
from ..skeleton import CANONICAL_PARENTS, JOINT_INDEX
from .actions import Keyframe, MeetGoal, SurfaceGoal, clavicle
from .body_model import SIDES, BodyModel  # noqa: F401  (BodyModel: imported from here by the builder, tests)

#: Elbow swivels tried about the shoulder-wrist axis, radians away from the goal's pole.
SWIVELS = torch.arange(-5, 7) * (math.pi / 6)
#: Finer swivels tried about the best of :data:`SWIVELS` when none clears the body but one nearly
#: does, radians.
SWIVEL_REFINE = torch.tensor([-20.0, -10.0, 10.0, 20.0]) * (math.pi / 180)
#: Cost of swinging the elbow half a turn away from the pole, in percent of the arm inside the body.
SWIVEL_COST = 0.3
#: Postures tried in turn while the arm does not clear the body: clavicle forward and up, palm pitch
#: (heel up), degrees.
POSTURES = ((0.0, 0.0, 0.0), (10.0, 0.0, 0.0), (0.0, -10.0, 0.0), (10.0, -10.0, 0.0), (20.0, 0.0, 0.0),
            (0.0, 10.0, 0.0), (20.0, -10.0, 0.0), (30.0, 0.0, 0.0), (30.0, 10.0, 0.0), (20.0, -20.0, 0.0),
            (30.0, -20.0, 0.0), (0.0, 0.0, 15.0), (40.0, 10.0, 15.0), (40.0, 20.0, 15.0))
#: Cost of 10° of posture (clavicle turn or palm pitch), in percent of the arm inside the body.
POSTURE_COST = 0.15
#: Share of an arm's vertices inside the body (percent) low enough to end the search.
CLEAR_SHARE = 0.3
#: Share of an arm's probes inside the body (percent) close enough to clear to look closer (finer
#: swivels, all the arm's vertices); a probe is about 1 %.
NEAR_CLEAR = 2.5
#: Rounds re-solving an arm whose goal moved after its search (keeping its elbow).
POLISH_PASSES = 2
#: Sideways turns tried for an arm without a goal until it clears the body, degrees, in the order
#: tried: raises (positive) clear a hanging arm of the hips and belly, lowers (negative) take a
#: raised, bent arm's hand away from the head (a wave on a large-headed body).
LIFTS = (0.0, 4.0, -4.0, 8.0, -8.0, 12.0, -12.0, 16.0, -16.0, 20.0, -20.0, 25.0, -25.0, 30.0, -30.0)
_F = torch.nn.functional


def base_rotations(base: dict) -> torch.Tensor:
    """(22, 3, 3) local rotations of a base pose (joint -> rotation vector in degrees)."""
    rv = torch.zeros(22, 3)
    for name, v in base.items():
        rv[JOINT_INDEX[name]] = torch.tensor(v, dtype=torch.float32) * (math.pi / 180)
    return roma.rotvec_to_rotmat(rv)


def _frame(x, y):
    """Rotation whose columns are x, y' (y orthogonalised), x × y'."""
    x = _F.normalize(x, dim=-1)
    y = _F.normalize(y - (y * x).sum(-1, keepdim=True) * x, dim=-1)
    return torch.stack([x, y, torch.linalg.cross(x, y, dim=-1)], dim=-1)


def _posed_point(p, n, w, A_R, A_t):
    """Pose one rest surface point and normal with skinning transforms (N, 3, 3), (N, 3)."""
    pp = skin(p[None], w[None], A_R, A_t)[0]
    nn = _F.normalize(torch.einsum("n,nij,j->i", w, A_R, n), dim=0)
    return pp, nn


def goal_targets(body: BodyModel, key: Keyframe, A_R, A_t):
    """side -> (target palm point, palm normal wanted, preferred finger direction or None, pole)."""
    out = {}
    for side, g in key.goals.items():
        if isinstance(g, SurfaceGoal):
            (p, n, w), = body.anchors([(g.bone, g.l, g.phi)])
            pp, nn = _posed_point(p, n, w, A_R, A_t)
            out[side] = (pp + g.offset * nn, -nn, None, g.pole)
        elif isinstance(g, MeetGoal):
            (p, n, w), = body.anchors([g.anchor])
            pp, _ = _posed_point(p, n, w, A_R, A_t)
            centre = pp + torch.tensor([0.0, g.up, g.forward]) * body.arm_length
            half = torch.tensor([g.gap / 2 + 0.25, 0.0, 0.0])
            fingers = torch.tensor([0.0, 1.0, 0.15]) if g.fingers_up else torch.tensor([0.0, 0.25, 1.0])
            out["left"] = (centre + half, torch.tensor([-1.0, 0.0, 0.0]), fingers, g.pole)
            out["right"] = (centre - half, torch.tensor([1.0, 0.0, 0.0]), fingers, g.pole)
    return out


def _dot(x, y):
    return (x * y).sum(-1, keepdim=True)


def _two_bone(S, W, a, b, pole):
    """Elbow positions for shoulder S, wrist targets W (C, 3), bone lengths a, b, elbows towards ``pole``
    (C, 3); returns the elbows and the wrists actually reached (C, 3)."""
    d_vec = W - S
    d = d_vec.norm(dim=-1, keepdim=True).clamp(abs(a - b) + 1e-3, a + b - 1e-3)
    u = _F.normalize(d_vec, dim=-1)
    v = pole - _dot(pole, u) * u
    down = torch.tensor([0.0, -1.0, 0.0]) - u[:, 1:2] * u  # a pole along the arm: elbow down
    v = _F.normalize(torch.where(v.norm(dim=-1, keepdim=True) < 1e-6, down, v), dim=-1)
    cos_a = ((a * a + d * d - b * b) / (2 * a * d)).clamp(-1, 1)
    return S + a * (cos_a * u + torch.sqrt(1 - cos_a ** 2) * v), S + d * u


def default_pole(side: str, pole=None) -> torch.Tensor:
    """(3,) a goal's elbow pole as a tensor; ``None``: down, out and back."""
    if pole is not None:
        return torch.as_tensor(pole, dtype=torch.float32)
    return torch.tensor([0.5 if side == "left" else -0.5, -1.0, -0.5])


def solve_arm(body: BodyModel, side: str, rot: torch.Tensor, target, normal, fingers, pole=None,
              pitch: float = 0.0) -> torch.Tensor:
    """Local rotations with one arm solved so its palm is at ``target`` facing ``-normal``.

    ``pole``: the direction the elbow points to, (3,) (see :func:`default_pole`) for one solution
    (22, 3, 3), or (C, 3) for C solutions (C, 22, 3, 3) that differ in the elbow's swivel only.
    ``pitch``: the hand tilted by this many degrees about its side axis through the palm point,
    heel away from the surface (the wrist skin, partly skinned to the forearm, then clears it).
    """
    S_ = SIDES[side]
    j = {k: JOINT_INDEX[f"{S_}{k}"] for k in ("Shoulder", "Arm", "ForeArm", "Hand")}
    pole = default_pole(side, pole)
    single = pole.ndim == 1
    pole = pole.reshape(-1, 3)
    rest = body.rest
    p_rest, n_rest, _ = body.palm[side]
    f0 = _F.normalize(body.hand_end[side] - rest[j["Hand"]], dim=0)
    hand_rest_frame = _frame(f0, n_rest)
    palm_offset = p_rest - rest[j["Hand"]]
    x0 = _F.normalize(rest[j["ForeArm"]] - rest[j["Arm"]], dim=0)
    x0f = _F.normalize(rest[j["Hand"]] - rest[j["ForeArm"]], dim=0)
    h0 = _F.normalize(torch.linalg.cross(x0, torch.tensor([0.0, 0.0, 1.0]), dim=0), dim=0)  # rest hinge axis
    g_rot, g_pos = forward_kinematics(rot[None], rest[0][None], body.offsets, CANONICAL_PARENTS)
    S = g_pos[0, j["Arm"]]
    normal = normal.expand_as(pole)
    fdir = (fingers if fingers is not None else _F.normalize(target - S, dim=0)).expand_as(pole)
    up = torch.tensor([0.0, 1.0, 0.0]) - normal[:, 1:2] * normal
    for _ in range(3):
        fd = fdir - _dot(fdir, normal) * normal
        fd = torch.where(fd.norm(dim=-1, keepdim=True) < 1e-4, up, fd)
        R_hand = _frame(fd, normal) @ hand_rest_frame.mT
        if pitch:
            side_axis = _F.normalize(torch.linalg.cross(_F.normalize(fd, dim=-1), normal, dim=-1), dim=-1)
            R_hand = roma.rotvec_to_rotmat(side_axis * math.radians(pitch)) @ R_hand
        W = target - R_hand @ palm_offset
        E, W_reach = _two_bone(S, W, body.upper[side], body.fore[side], pole)
        x1 = _F.normalize(E - S, dim=-1)
        y1 = _F.normalize(W_reach - E, dim=-1)
        if fingers is None:
            fdir = y1  # fingers continue the forearm
    h1 = torch.linalg.cross(x1, y1, dim=-1)
    straight = h1.norm(dim=-1, keepdim=True) < 1e-5  # straight arm: hinge from the pole
    h1 = _F.normalize(torch.where(straight, torch.linalg.cross(x1, -pole, dim=-1), h1), dim=-1)
    # (bone direction, hinge) frames at rest and posed: the elbow only bends about its hinge
    R_arm = _frame(x1, h1) @ _frame(x0, h0).mT
    R_fore = _frame(y1, h1) @ _frame(x0f, h0).mT
    out = rot.expand(pole.shape[0], -1, -1, -1).clone()
    out[:, j["Arm"]] = g_rot[0, j["Shoulder"]].T @ R_arm
    out[:, j["ForeArm"]] = R_arm.mT @ R_fore
    out[:, j["Hand"]] = R_fore.mT @ R_hand
    return out[0] if single else out


ASSIST = {"head": ("Neck", "Head"), "left_leg": ("Hips", "Spine", "Spine1"),
          "right_leg": ("Hips", "Spine", "Spine1")}
UPLEGS = (JOINT_INDEX["LeftUpLeg"], JOINT_INDEX["RightUpLeg"])
ASSIST_LIMIT_DEG = 12.0  # most extra bend per assist joint; beyond it the goal is out of this body's reach


def _pose(body, rot):
    g_rot, g_pos = forward_kinematics(rot[None], body.rest[0][None], body.offsets, CANONICAL_PARENTS)
    A_R, A_t = skinning_transforms(g_rot[0], g_pos[0], body.rest)
    return g_rot[0], g_pos[0], A_R, A_t


def _assist(body, key, rot, max_iter: int = 16):
    """Bend the neck (head goals) or the spine (leg goals) until every goal is within arm's reach.

    Short-armed bodies cannot reach the back of their head or their knees from the keyframe's base
    pose; a person would tilt the head or bend over. Each step rotates the assist joints by up to 8°
    about the axis that brings the target and the shoulder together.
    """
    from ..sensors.bones import BONES, BONE_INDEX

    parts = {s: BONES[BONE_INDEX[g.bone]].part for s, g in key.goals.items() if isinstance(g, SurfaceGoal)}
    joints = sorted({j for p in parts.values() for j in ASSIST.get(p, ())}, key=lambda n: JOINT_INDEX[n])
    if not joints:
        return rot
    budget = math.radians(ASSIST_LIMIT_DEG) * len(joints)
    for _ in range(max_iter):
        if budget <= 0:
            return rot
        g_rot, g_pos, A_R, A_t = _pose(body, rot)
        goals = goal_targets(body, key, A_R, A_t)
        worst = None
        for side, (target, *_r) in goals.items():
            S = g_pos[JOINT_INDEX[f"{SIDES[side]}Arm"]]
            gap = float((target - S).norm()) - 0.92 * (body.upper[side] + body.fore[side])
            if gap > 0 and (worst is None or gap > worst[0]):
                worst = (gap, side, target, S)
        if worst is None:
            return rot
        gap, side, target, S = worst
        angle = 0.0
        for name in joints:
            J = JOINT_INDEX[name]
            P = g_pos[J]
            moving_target = parts[side] == "head"
            a, b = (target - P, S - P) if moving_target else (S - P, target - P)
            axis = torch.linalg.cross(a, b, dim=0)
            if axis.norm() < 1e-6:
                continue
            angle = min(math.radians(5), gap / max(float(a.norm()), 1.0) / len(joints), budget / len(joints))
            R = roma.rotvec_to_rotmat(_F.normalize(axis, dim=0) * angle)
            if J == 0:  # tilt the pelvis, not the legs: the thighs keep their global rotation
                old = rot[0].clone()
                rot[0] = R @ rot[0]
                for u in UPLEGS:
                    rot[u] = rot[0].mT @ old @ rot[u]
            else:
                parent = g_rot[CANONICAL_PARENTS[J]]
                rot[J] = parent.mT @ R @ parent @ rot[J]
            g_rot, g_pos, A_R, A_t = _pose(body, rot)
        budget -= angle * len(joints)
    return rot


def with_clavicle(rot: torch.Tensor, side: str, forward: float, up: float) -> torch.Tensor:
    """Local rotations with one clavicle turned further ``forward`` and ``up`` (degrees, see
    :func:`meshret.procedural.actions.clavicle`)."""
    if not forward and not up:
        return rot
    out = rot.clone()
    j = JOINT_INDEX[f"{SIDES[side]}Shoulder"]
    out[j] = base_rotations(clavicle(side, forward, up))[j] @ rot[j]
    return out


def _swivel_poles(body: BodyModel, side: str, rot, target, pole, swivels) -> torch.Tensor:
    """(C, 3) the pole turned about the shoulder-target axis by each swivel (radians)."""
    axis = _F.normalize(target - _pose(body, rot)[1][JOINT_INDEX[f"{SIDES[side]}Arm"]], dim=0)
    return roma.rotvec_to_rotmat(swivels[:, None] * axis) @ pole


def _swivel_costs(body: BodyModel, side: str, rot, target, normal, fingers, pole, pitch):
    """Swivel solutions (C, 22, 3, 3), their costs (C,) and their shares of the arm inside (C,).

    :data:`SWIVELS` first; when none clears the probes but one nearly does, :data:`SWIVEL_REFINE`
    around the cheapest.
    """
    def solve(swivels):
        cands = solve_arm(body, side, rot, target, normal, fingers,
                          _swivel_poles(body, side, rot, target, pole, swivels), pitch)
        return cands, body.arm_inside(cands, side)

    swivels = SWIVELS
    cands, inside = solve(swivels)
    if 0 < inside.min() <= NEAR_CLEAR:
        margin = inside + 0.5 * (inside.roll(1) + inside.roll(-1))
        centre = swivels[int((margin + SWIVEL_COST * swivels.abs() / math.pi).argmin())]
        more, more_inside = solve(centre + SWIVEL_REFINE)
        swivels, order = torch.cat([swivels, centre + SWIVEL_REFINE]).sort()
        cands, inside = torch.cat([cands, more])[order], torch.cat([inside, more_inside])[order]
    margin = inside + 0.5 * (inside.roll(1) + inside.roll(-1))  # neighbours in angle (a full turn)
    turn = torch.remainder(swivels + math.pi, 2 * math.pi) - math.pi
    return cands, margin + SWIVEL_COST * turn.abs() / math.pi, inside


def solve_arm_clear(body: BodyModel, side: str, rot: torch.Tensor, goal, previous: tuple | None = None,
                    others: tuple = (), follow=None):
    """:func:`solve_arm` with the elbow swivel and posture that keep the arm out of the body.

    ``goal(rot)`` gives the arm's (target, normal, fingers, pole) in a pose (see :func:`goal_targets`).
    Every swivel of :data:`SWIVELS` (the pole turned about the shoulder-target axis) puts the palm on
    the target; its cost is the share of the arm's probe points inside the body (plus half of each
    neighbouring swivel's, which favours a margin) and :data:`SWIVEL_COST` per half turn away from
    the pole. The :data:`POSTURES` (clavicle, palm pitch) are tried in order, each adding
    :data:`POSTURE_COST` per 10°. ``previous``, the arm's (posture, elbow direction) at the keyframe
    before, is kept if it still clears: that posture is tried first and that elbow direction replaces
    the goal's pole, so that consecutive keyframes (and the frames between) stay alike. The
    cheapest swivel of each posture is checked on all the arm's vertices (when the probes find it
    nearly clear), and so are the ``others`` arms (solved before, re-posed by ``follow(rot)`` for the
    skin this clavicle and arm moved); the first posture with at most :data:`CLEAR_SHARE` of any of
    them inside the body ends the search. The cheapest solution so checked wins. Returns
    (rotations (22, 3, 3), posture).
    """
    first, elbow = previous if previous is not None else (None, None)
    best_cost, best = math.inf, None
    for posture in ((first,) if first else ()) + tuple(p for p in POSTURES if p != first):
        prot, elev, pitch = posture
        r = with_clavicle(rot, side, prot, elev)
        r = follow(r) if follow is not None else r  # the other arms re-solved for the chest it moved
        target, normal, fingers, pole = goal(r)  # the chest skin follows the clavicle
        pole = elbow if elbow is not None else default_pole(side, pole)
        cands, cost, inside = _swivel_costs(body, side, r, target, normal, fingers, pole, pitch)
        i = int(cost.argmin())
        cand = follow(cands[i]) if follow is not None else cands[i]  # this arm's skin may carry their goals
        dense = float(inside[i])  # far from clear on the probes: no need to count every vertex
        if dense <= NEAR_CLEAR:
            dense = float(body.arm_inside(cand[None], side, dense=True)[0])
        for other in others:  # the clavicle moves the chest under the other hand too
            dense = max(dense, float(body.arm_inside(cand[None], other, dense=True)[0]))
        total = float(cost[i] - inside[i]) + dense + POSTURE_COST * (abs(prot) + abs(elev) + abs(pitch)) / 10
        if total < best_cost:
            best_cost, best = total, (cand, posture)
        if dense <= CLEAR_SHARE:
            break
    return best


def _rotate_global(body: BodyModel, rot: torch.Tensor, joint: int, R: torch.Tensor) -> torch.Tensor:
    """Local rotations with ``joint``'s global rotation pre-multiplied by R (C, 3, 3): (C, 22, 3, 3)."""
    g_rot, _ = forward_kinematics(rot[None], body.rest[0][None], body.offsets, CANONICAL_PARENTS)
    parent = g_rot[0, CANONICAL_PARENTS[joint]]
    out = rot.expand(R.shape[0], -1, -1, -1).clone()
    out[:, joint] = parent.mT @ R @ parent @ rot[joint]
    return out


def clear_hanging_arm(body: BodyModel, rot: torch.Tensor, side: str) -> torch.Tensor:
    """Local rotations with one arm (without a goal) turned sideways by the first of :data:`LIFTS`
    that clears the body, on all the arm's vertices (the highest raise when none does)."""
    sgn = 1.0 if side == "left" else -1.0
    R = roma.rotvec_to_rotmat(torch.tensor(LIFTS)[:, None] * (sgn * math.pi / 180) * torch.tensor([0.0, 0.0, 1.0]))
    cands = _rotate_global(body, rot, JOINT_INDEX[f"{SIDES[side]}Arm"], R)
    for cand in cands:
        if body.arm_inside(cand[None], side, dense=True)[0] == 0:
            return cand
    return cands[LIFTS.index(max(LIFTS))]


def _elbow_direction(body: BodyModel, rot: torch.Tensor, side: str) -> torch.Tensor:
    """(3,) shoulder-to-elbow direction of one arm in the pose ``rot``."""
    g_pos = _pose(body, rot)[1]
    S_ = SIDES[side]
    return _F.normalize(g_pos[JOINT_INDEX[f"{S_}ForeArm"]] - g_pos[JOINT_INDEX[f"{S_}Arm"]], dim=0)


def _solve_goals(body: BodyModel, key: Keyframe, rot: torch.Tensor, previous: dict) -> torch.Tensor:
    """Local rotations with the keyframe's hand goals solved, out of the body, from the pose ``rot``.

    The arms are solved in the order of ``key.goals``, each goal found on the pose solved so far: a
    goal may sit on an arm solved before it (arms crossed: one hand on the other arm). A clavicle
    turned for one arm moves the chest skin, and with it the goal of an arm solved before that may
    rest on it: every posture tried re-solves those arms first (keeping their elbows), and they must
    stay clear too. Last an arm whose goal still moved is solved again for it (:data:`POLISH_PASSES`
    rounds). ``previous`` (side -> (posture, elbow direction) at the keyframe before, see
    :func:`solve_arm_clear`) is updated.
    """
    def goal(side, rot):
        return goal_targets(body, key, *_pose(body, rot)[2:])[side]

    def resolve(side, rot):  # the arm solved again for its goal in this pose, keeping its elbow
        target, normal, fingers, _pole = goal(side, rot)
        return solve_arm(body, side, rot, target, normal, fingers, _elbow_direction(body, rot, side), postures[side][2])

    def follow(rot, done):
        for side in done:
            rot = resolve(side, rot)
        return rot

    sides, postures = list(goal_targets(body, key, *_pose(body, rot)[2:])), {}
    for n, side in enumerate(sides):
        done = tuple(sides[:n])
        rot, postures[side] = solve_arm_clear(body, side, rot, lambda r, side=side: goal(side, r),
                                              previous=previous.get(side), others=done,
                                              follow=lambda r, done=done: follow(r, done))
    used = {side: goal(side, rot) for side in sides}
    for _ in range(POLISH_PASSES):
        for side in sides:
            if float((goal(side, rot)[0] - used[side][0]).norm()) > 1e-3:
                rot = resolve(side, rot)
            used[side] = goal(side, rot)
    previous.update({side: (postures[side], _elbow_direction(body, rot, side)) for side in sides})
    return rot


def _solve_key(body: BodyModel, key: Keyframe, previous: dict):
    """(22, 3, 3) local rotations of one keyframe and its largest palm-to-target distance (cm)."""
    rot = base_rotations(key.base)
    if key.goals:
        rot = _solve_goals(body, key, _assist(body, key, rot), previous)
    sides = set(goal_targets(body, key, *_pose(body, rot)[2:])) if key.goals else set()
    for side in SIDES:
        if side not in sides:
            rot = clear_hanging_arm(body, rot, side)
    err = 0.0
    if key.goals:  # measured against the goals of the final pose (a goal on an arm moves with it)
        _, _, A_R, A_t = _pose(body, rot)
        for side, (target, *_rest) in goal_targets(body, key, A_R, A_t).items():
            p, n, w = body.palm[side]
            err = max(err, float((skin(p[None], w[None], A_R, A_t)[0] - target).norm()))
    return rot, err


def solve_keyframes(body: BodyModel, keyframes: list[Keyframe], return_report: bool = False):
    """(K, 22, 3, 3) local rotations of keyframes, their hand goals solved on this body.

    With ``return_report`` also the largest palm-to-target distance per keyframe (cm). The keyframes
    are solved in order, each arm keeping its posture and elbow of the previous keyframe if they
    still clear the body (an approach and its contact look alike); a keyframe seen before is not
    solved again, and one without goals (the rest pose of most clips) is solved once per body.
    """
    out, report, solved, previous = [], [], {}, {}
    for key in keyframes:
        sig = repr((sorted(key.base.items()), sorted(key.goals.items())))
        cache = solved if key.goals else body.solved
        if sig not in cache:
            cache[sig] = _solve_key(body, key, previous)
        rot, err = cache[sig]
        out.append(rot)
        report.append(err)
    rots = torch.stack(out)
    return (rots, torch.tensor(report)) if return_report else rots
