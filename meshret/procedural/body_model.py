"""A character prepared for solving actions on it: surface anchors, palms, bone lengths, arm-inside probes.

The inside test is the penetration measure's (:mod:`meshret.metrics.penetration`: generalized winding
numbers of the arm's vertices against the body surface without the arms); :mod:`meshret.procedural.solve`
asks it while it searches an arm's posture.
"""

from __future__ import annotations

import math

import torch

from ..kinematics import expand_points, forward_kinematics, lbs_points, skinning_transforms
from ..metrics.penetration import split_body
from ..metrics.winding import FOUR_PI, WindingTree, solid_angle_sums
from ..skeleton import CANONICAL_PARENTS, JOINT_INDEX, PART_INDEX

PALM_PHI = {"left": 1.5 * math.pi, "right": 0.5 * math.pi}  # the palm faces -Y in the T-pose
SIDES = {"left": "Left", "right": "Right"}


class BodyModel:
    """A character prepared for solving: surface anchors, palms, bone lengths, arm probes.

    ``probes_per_arm`` arm vertices of each side are tested against the rest of the body when an
    elbow swivel and posture are searched (:meth:`arm_inside`); the search's pick is checked on all
    of them. Keyframes without goals (rest poses) are solved once per body (:attr:`solved`).
    """

    def __init__(self, character, probes_per_arm: int = 100):
        from ..sensors.bones import BONE_INDEX, bone_endpoints
        from ..sensors.layouts import CoordsLayout
        from ..sensors.scs import extract_sensors

        self.character = character
        self._bone_index, self._extract, self._layout = BONE_INDEX, extract_sensors, CoordsLayout
        self.offsets = character.skeleton.offsets
        self.rest = character.rest_joints
        self._anchor_cache: dict = {}
        self.solved: dict = {}  # keyframes without goals: signature -> (rotations, 0.0)
        ends = bone_endpoints(character)
        self.hand_end = {s: ends[BONE_INDEX[f"{S}Hand"]][1] for s, S in SIDES.items()}
        palms = self.anchors([("LeftHand", 0.45, PALM_PHI["left"]), ("RightHand", 0.45, PALM_PHI["right"])])
        self.palm = {"left": palms[0], "right": palms[1]}
        j = JOINT_INDEX
        self.upper = {s: float((self.rest[j[f"{S}ForeArm"]] - self.rest[j[f"{S}Arm"]]).norm()) for s, S in SIDES.items()}
        self.fore = {s: float((self.rest[j[f"{S}Hand"]] - self.rest[j[f"{S}ForeArm"]]).norm()) for s, S in SIDES.items()}
        self.arm_length = self.upper["left"] + self.fore["left"]
        self._prepare_arm_tests(probes_per_arm)

    def _prepare_arm_tests(self, probes_per_arm: int) -> None:
        """The arm / body split of the penetration measure, each arm's probes, and per arm the body
        faces that do not move with it (in a winding tree) and those that do (a small patch)."""
        ch = self.character
        parts, V = ch.parts, ch.num_vertices
        self.split = split_body(ch.faces, parts, ch.vertices)
        self._expanded = expand_points(ch.vertices, ch.weights)
        self.arm_vertices, self.probes, self._static, self._moving = {}, {}, {}, {}
        reference = self.split.extend(ch.vertices[None])[0]
        weights = torch.cat([ch.weights, ch.weights.new_zeros(len(self.split.apex_groups), 22)])
        faces = self.split.faces
        apex_x = torch.tensor([float(ch.vertices[g, 0].mean()) for g in self.split.apex_groups])
        for side, S in SIDES.items():
            idx = self.split.arm_index[parts[self.split.arm_index] == PART_INDEX[f"{side}_arm"]]
            self.arm_vertices[side] = idx
            self.probes[side] = idx[:: max(1, len(idx) // probes_per_arm)]  # spread: the split's order is coherent
            arm_w = weights[:, [JOINT_INDEX[f"{S}{k}"] for k in ("Arm", "ForeArm", "Hand")]].sum(1)
            own_apex = torch.cat([torch.zeros(V, dtype=torch.bool), (apex_x > 0) == (side == "left")])
            moving = (arm_w[faces] > 0).any(1) | own_apex[faces].any(1)
            self._static[side] = WindingTree(faces[~moving], reference, leaf_size=16)
            self._moving[side] = faces[moving]

    def posed_vertices(self, rot: torch.Tensor) -> torch.Tensor:
        """(C, V, 3) skinned vertices of C poses (C, 22, 3, 3), root at its rest position, cm."""
        root = self.rest[0].expand(rot.shape[0], 3)
        g_rot, g_pos = forward_kinematics(rot, root, self.offsets, CANONICAL_PARENTS)
        return lbs_points(self._expanded, *skinning_transforms(g_rot, g_pos, self.rest))

    def arm_inside(self, rot: torch.Tensor, side: str, dense: bool = False) -> torch.Tensor:
        """(C,) percentage of one arm's points inside the rest of the body, for C poses.

        The inside test of :func:`meshret.metrics.penetration.penetration` (winding number > 0.5
        against the body surface without the arms, shoulder cuts capped), on the arm's :attr:`probes`
        or, ``dense``, on all its vertices. The poses may differ only in this arm's ``Arm``,
        ``ForeArm`` and ``Hand`` joints: the body faces that do not move with them are summed once
        with a winding tree, the few that do exactly per pose.
        """
        posed = self.split.extend(self.posed_vertices(rot))
        pts = posed[:, (self.arm_vertices if dense else self.probes)[side]]  # (C, P, 3)
        w = self._static[side](posed[:1], pts.reshape(-1, 3)).reshape(pts.shape[:2])
        w = w + _patch_winding(pts, posed[:, self._moving[side]])
        return (w > 0.5).float().mean(1) * 100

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


def _patch_winding(points: torch.Tensor, tri: torch.Tensor, far: float = 2.0) -> torch.Tensor:
    """(C, P) winding numbers of small triangle patches (C, F, 3, 3) at points (C, P, 3).

    Exact (summed solid angles) for points within ``far`` patch radii of the patch's centre, its
    dipole term ``N · (c - p) / |c - p|³ / 4π`` beyond (error below 0.02 at two radii).
    """
    a, b, c = tri.unbind(-2)
    area = 0.5 * torch.linalg.cross(b - a, c - a, dim=-1)
    centres = (a + b + c) / 3
    mass = area.norm(dim=-1, keepdim=True)
    centre = (centres * mass).sum(1) / mass.sum(1).clamp(min=1e-12)
    radius = (centres - centre[:, None]).norm(dim=-1).amax(1)
    u = centre[:, None] - points
    d = u.norm(dim=-1).clamp(min=1e-6)
    w = (u * area.sum(1)[:, None]).sum(-1) / d ** 3
    for k in range(points.shape[0]):
        near = (d[k] <= far * radius[k]).nonzero()[:, 0]
        if near.numel():
            w[k, near] = solid_angle_sums(points[k, near], tri[k].expand(near.numel(), -1, -1, -1))
    return w / FOUR_PI
