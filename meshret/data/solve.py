"""Solve procedural actions on a character's own body: hand goals -> arm rotations, exactly.

Every keyframe with hand goals is solved on the character's own mesh, analytically:

1. The goal's surface point and normal are found on this body through its semantic coordinate
   (bone, l, φ) — the sensor machinery — and posed with the keyframe's base pose (spine, legs).
2. The hand's global orientation is chosen so that the palm's outward normal faces the surface (or
   the other palm) and the fingers continue the forearm within the tangent plane (two fixed-point
   passes), and the wrist target follows from the rest offset of the palm point from the wrist.
3. Two-bone IK (law of cosines) places the elbow in the plane of a pole direction (elbows down and
   out by default); the upper-arm and forearm rotations follow from the bone directions and the
   bend-plane normal, so the elbow only flexes about its hinge.

The palm then lands on the target to float precision whenever the target is within reach. An
optional gradient refinement (:func:`push_out`) moves arms out of the body where an arm point is
found inside, by a signed-distance proxy against the posed body vertices.
"""

from __future__ import annotations

import math

import roma
import torch

from ..kinematics import forward_kinematics, skin, skinning_transforms
from ..skeleton import CANONICAL_PARENTS, JOINT_INDEX, PART_INDEX
from .actions import Keyframe, MeetGoal, SurfaceGoal

PALM_PHI = {"left": 1.5 * math.pi, "right": 0.5 * math.pi}  # the palm faces -Y in the T-pose
SIDES = {"left": "Left", "right": "Right"}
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


class BodyModel:
    """A character prepared for solving: surface anchors, palms, bone lengths, body proxy."""

    def __init__(self, character, max_body: int = 2000, max_arm: int = 300):
        import trimesh

        from ..sensors.bones import BONE_INDEX, bone_endpoints
        from ..sensors.layouts import CoordsLayout
        from ..sensors.scs import extract_sensors

        self.character = character
        self._bone_index, self._extract, self._layout = BONE_INDEX, extract_sensors, CoordsLayout
        self.offsets = character.skeleton.offsets
        self.rest = character.rest_joints
        self._anchor_cache: dict = {}
        ends = bone_endpoints(character)
        self.hand_end = {s: ends[BONE_INDEX[f"{S}Hand"]][1] for s, S in SIDES.items()}
        palms = self.anchors([("LeftHand", 0.45, PALM_PHI["left"]), ("RightHand", 0.45, PALM_PHI["right"])])
        self.palm = {"left": palms[0], "right": palms[1]}
        j = JOINT_INDEX
        self.upper = {s: float((self.rest[j[f"{S}ForeArm"]] - self.rest[j[f"{S}Arm"]]).norm()) for s, S in SIDES.items()}
        self.fore = {s: float((self.rest[j[f"{S}Hand"]] - self.rest[j[f"{S}ForeArm"]]).norm()) for s, S in SIDES.items()}
        self.arm_length = self.upper["left"] + self.fore["left"]
        mesh = trimesh.Trimesh(character.vertices.numpy(), character.faces.numpy(), process=False)
        normals = torch.tensor(mesh.vertex_normals.copy(), dtype=torch.float32)
        parts = character.parts
        arm = (parts == PART_INDEX["left_arm"]) | (parts == PART_INDEX["right_arm"])
        body_idx = (~arm).nonzero()[:, 0]
        body_idx = body_idx[:: max(1, len(body_idx) // max_body)]
        w = character.weights
        attached = w[:, [j[n] for n in ("LeftShoulder", "RightShoulder", "Spine2")]].sum(1) > 0.3
        arm_idx = (arm & ~attached).nonzero()[:, 0]
        arm_idx = arm_idx[:: max(1, len(arm_idx) // max_arm)]
        self.body_points, self.body_normals, self.body_weights = character.vertices[body_idx], normals[body_idx], w[body_idx]
        self.arm_points, self.arm_weights = character.vertices[arm_idx], w[arm_idx]

    def anchors(self, coords):
        """Rest surface points of semantic coordinates [(bone, l, φ)]: list of (point, normal, weights)."""
        key = tuple(coords)
        if key in self._anchor_cache:
            return self._anchor_cache[key]
        c = torch.tensor([[self._bone_index[b], l, phi % (2 * math.pi)] for b, l, phi in coords], dtype=torch.float32)
        s = self._extract(self.character, self._layout(c, name="anchors"), cache=False)
        out = []
        for i, (b, l, phi) in enumerate(coords):
            if not bool(s.valid[i]):
                raise ValueError(f"{self.character.name}: no surface at ({b}, l={l:.2f}, φ={phi:.2f}) for a hand goal")
            out.append((s.points[i], s.frames[i, 0], s.weights[i]))
        self._anchor_cache[key] = out
        return out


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


def _two_bone(S, W, a, b, pole):
    """Elbow position for shoulder S, wrist target W, bone lengths a, b, elbow towards ``pole``."""
    d_vec = W - S
    d = d_vec.norm().clamp(abs(a - b) + 1e-3, a + b - 1e-3)
    u = _F.normalize(d_vec, dim=0)
    v = pole - (pole @ u) * u
    if v.norm() < 1e-6:
        v = torch.tensor([0.0, -1.0, 0.0]) - u[1] * u
    v = _F.normalize(v, dim=0)
    cos_a = ((a * a + d * d - b * b) / (2 * a * d)).clamp(-1, 1)
    return S + a * (cos_a * u + torch.sqrt(1 - cos_a ** 2) * v), S + d * u


def solve_arm(body: BodyModel, side: str, rot: torch.Tensor, target, normal, fingers, pole=None) -> torch.Tensor:
    """Local rotations (22, 3, 3) with one arm solved so its palm is at ``target`` facing ``-normal``."""
    S_ = SIDES[side]
    j = {k: JOINT_INDEX[f"{S_}{k}"] for k in ("Shoulder", "Arm", "ForeArm", "Hand")}
    sgn = 1.0 if side == "left" else -1.0
    pole = torch.tensor(pole, dtype=torch.float32) if pole is not None else torch.tensor([0.5 * sgn, -1.0, -0.5])
    rest = body.rest
    p_rest, n_rest, _ = body.palm[side]
    f0 = _F.normalize(body.hand_end[side] - rest[j["Hand"]], dim=0)
    hand_rest_frame = _frame(f0, n_rest)
    palm_offset = p_rest - rest[j["Hand"]]
    x0 = _F.normalize(rest[j["ForeArm"]] - rest[j["Arm"]], dim=0)
    x0f = _F.normalize(rest[j["Hand"]] - rest[j["ForeArm"]], dim=0)
    h0 = _F.normalize(torch.linalg.cross(x0, torch.tensor([0.0, 0.0, 1.0]), dim=0), dim=0)  # rest hinge axis
    rot = rot.clone()
    g_rot, g_pos = forward_kinematics(rot[None], rest[0][None], body.offsets, CANONICAL_PARENTS)
    g_rot, g_pos = g_rot[0], g_pos[0]
    S = g_pos[j["Arm"]]
    fdir = fingers if fingers is not None else _F.normalize(target - S, dim=0)
    for _ in range(3):
        fd = fdir - (fdir @ normal) * normal
        if fd.norm() < 1e-4:
            fd = torch.tensor([0.0, 1.0, 0.0]) - normal[1] * normal
        R_hand = _frame(fd, normal) @ hand_rest_frame.mT
        W = target - R_hand @ palm_offset
        E, W_reach = _two_bone(S, W, body.upper[side], body.fore[side], pole)
        x1 = _F.normalize(E - S, dim=0)
        y1 = _F.normalize(W_reach - E, dim=0)
        if fingers is None:
            fdir = y1  # fingers continue the forearm
    h1 = torch.linalg.cross(x1, y1, dim=0)
    if h1.norm() < 1e-5:  # straight arm: hinge from the pole
        h1 = torch.linalg.cross(x1, -pole, dim=0)
    h1 = _F.normalize(h1, dim=0)
    # (bone direction, hinge) frames at rest and posed: the elbow only bends about its hinge
    R_arm = _frame(x1, h1) @ _frame(x0, h0).mT
    R_fore = _frame(y1, h1) @ _frame(x0f, h0).mT
    parent = g_rot[j["Shoulder"]]
    rot[j["Arm"]] = parent.T @ R_arm
    rot[j["ForeArm"]] = R_arm.T @ R_fore
    rot[j["Hand"]] = R_fore.T @ R_hand
    return rot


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


def solve_keyframes(body: BodyModel, keyframes: list[Keyframe], return_report: bool = False):
    """(K, 22, 3, 3) local rotations of keyframes, their hand goals solved on this body.

    With ``return_report`` also the largest palm-to-target distance per keyframe (cm).
    """
    out, report = [], []
    for key in keyframes:
        rot = base_rotations(key.base)
        err = 0.0
        if key.goals:
            rot = _assist(body, key, rot)
            _, _, A_R, A_t = _pose(body, rot)
            goals = goal_targets(body, key, A_R, A_t)
            for side, (target, normal, fingers, pole) in goals.items():
                rot = solve_arm(body, side, rot, target, normal, fingers, pole)
            _, _, A_R, A_t = _pose(body, rot)
            for side, (target, *_rest) in goals.items():
                p, n, w = body.palm[side]
                err = max(err, float((skin(p[None], w[None], A_R, A_t)[0] - target).norm()))
        out.append(rot)
        report.append(err)
    rots = torch.stack(out)
    return (rots, torch.tensor(report)) if return_report else rots
