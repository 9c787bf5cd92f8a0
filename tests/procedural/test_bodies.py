"""Procedural characters: shapes, skeletons, watertight meshes, skin weights and their behaviour under LBS."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from meshret.character import default_parts
from meshret.procedural.bodies import PRESETS, BodyShape, body_layout, make_character, make_population, make_skeleton
from meshret.errors import InvalidValueError
from meshret.kinematics import forward_kinematics, skin, skinning_transforms
from meshret.skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS, JOINT_INDEX, PART_INDEX, children_of

JI = JOINT_INDEX


@pytest.fixture(scope="module")
def population():
    """The eight presets (make_population(8, seed=0)), built once for the module (~3 s)."""
    return make_population(8, seed=0)


@pytest.fixture(scope="module")
def average(population):
    return population[0]


def _posed(char, rotations):
    """Skin ``char`` with local rotations {joint name: (3, 3)} (others identity), root at rest."""
    R = torch.eye(3).repeat(len(CANONICAL_JOINTS), 1, 1)
    for name, rot in rotations.items():
        R[JI[name]] = rot
    sk = char.skeleton
    g_rot, g_pos = forward_kinematics(R, sk.offsets[0], sk.offsets, sk.parents)
    A_rot, A_t = skinning_transforms(g_rot, g_pos, sk.rest_positions)
    return skin(char.vertices, char.weights, A_rot, A_t)


def _rot_z(deg):
    t = math.radians(deg)
    return torch.tensor([[math.cos(t), -math.sin(t), 0.0], [math.sin(t), math.cos(t), 0.0], [0.0, 0.0, 1.0]])


# ------------------------------------------------------------------------------------------ shapes


def test_shape_defaults_presets_and_validation():
    assert BodyShape() == PRESETS["average"]
    assert {"average", "skinny", "obese", "child", "giant", "cartoon", "long_arms", "broad"} <= set(PRESETS)
    assert BodyShape.preset("cartoon").head_scale > 1.5 and BodyShape.preset("cartoon").leg_ratio < 0.8
    with pytest.raises(InvalidValueError, match="height_cm"):
        BodyShape(height_cm=20.0)
    with pytest.raises(InvalidValueError, match="belly"):
        BodyShape(belly=1.5)
    with pytest.raises(InvalidValueError, match="presets are"):
        BodyShape.preset("elf")


def test_random_shapes_are_deterministic_and_wide():
    assert BodyShape.random(7) == BodyShape.random(np.random.default_rng(7))
    assert BodyShape.random(7) != BodyShape.random(8)
    rng = np.random.default_rng(0)
    shapes = [BodyShape.random(rng) for _ in range(200)]
    h = np.array([s.height_cm for s in shapes])
    assert h.min() < 115 and h.max() > 225
    assert max(s.head_scale for s in shapes) > 1.6
    assert min(s.limb_thickness for s in shapes) < 0.75 and max(s.limb_thickness for s in shapes) > 1.6
    near = BodyShape.random(3, style="obese")
    assert abs(near.limb_thickness / PRESETS["obese"].limb_thickness - 1) < 0.08


# ---------------------------------------------------------------------------------------- skeleton


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_skeleton_is_a_canonical_t_pose(name):
    shape = PRESETS[name]
    sk = make_skeleton(shape)
    assert sk.names == list(CANONICAL_JOINTS) and sk.parents == list(CANONICAL_PARENTS)
    J = sk.rest_positions.numpy()
    assert (np.linalg.norm(sk.offsets[1:].numpy(), axis=1) > 1.0).all()  # every bone has a length
    ends = body_layout(shape).ends
    for leaf in ("Head", "LeftHand", "RightHand", "LeftToeBase", "RightToeBase"):
        assert np.linalg.norm(ends[leaf] - J[JI[leaf]]) > 1.0
    for side, sign in (("Left", 1), ("Right", -1)):
        arm = J[[JI[f"{side}Arm"], JI[f"{side}ForeArm"], JI[f"{side}Hand"]]]
        assert np.allclose(arm[:, 1], arm[0, 1]) and np.allclose(arm[:, 2], 0.0)  # horizontal, along X
        assert (np.diff(arm[:, 0] * sign) > 0).all()  # the character's left is +X
        assert J[JI[f"{side}ToeBase"], 2] > J[JI[f"{side}Foot"], 2]  # feet point +Z
        assert 0.0 <= J[JI[f"{side}ToeBase"], 1] < 0.02 * shape.height_cm
    assert J[JI["Hips"], 1] > J[JI["LeftUpLeg"], 1] > J[JI["LeftLeg"], 1] > J[JI["LeftFoot"], 1]
    assert J[JI["Head"], 1] > J[JI["Neck"], 1] > J[JI["Spine2"], 1] > J[JI["Spine1"], 1] > J[JI["Spine"], 1]


def test_skeleton_follows_the_shape():
    base = make_skeleton(BodyShape()).rest_positions
    long_arms = make_skeleton(BodyShape(arm_ratio=1.3)).rest_positions
    reach = lambda J: float(J[JI["LeftHand"], 0] - J[JI["LeftArm"], 0])  # noqa: E731
    assert reach(long_arms) > 1.2 * reach(base)
    short_legs = make_skeleton(BodyShape(leg_ratio=0.75)).rest_positions
    assert short_legs[JI["LeftUpLeg"], 1] < 0.95 * base[JI["LeftUpLeg"], 1]


# ------------------------------------------------------------------------------------------- meshes


def test_population_meshes(population):
    assert [c.name for c in population] == [f"proc_{i:03d}_{n}" for i, n in enumerate(PRESETS)]
    for c in population:
        mesh = c.to_trimesh()
        assert mesh.is_watertight, c.name
        assert mesh.volume > 0, c.name  # normals outward
        assert 3000 <= c.num_vertices <= 15000, (c.name, c.num_vertices)
        assert torch.isfinite(c.vertices).all()
        assert abs(float(c.vertices[:, 1].min())) < 0.01 * c.height  # feet on the floor
        # the skeleton is make_skeleton of the shape, the mesh sits on it
        assert c.skeleton.offsets.shape == (22, 3)


def test_weights_and_parts(population):
    for c in population:
        W = c.weights
        assert W.shape == (c.num_vertices, 22)
        assert torch.isfinite(W).all() and (W >= 0).all()
        assert torch.allclose(W.sum(1), torch.ones(c.num_vertices), atol=1e-5)
        assert torch.equal(c.parts, default_parts(W))
        counts = torch.bincount(c.parts, minlength=6)
        assert (counts > 100).all(), (c.name, counts.tolist())  # every body part is present


def test_population_heights_span(population):
    h = np.array([c.height for c in population])
    med = np.median(h)
    assert h.min() <= 0.6 * med and h.max() >= 1.4 * med, h


def test_determinism():
    shape = BodyShape.random(11)
    a, b = make_character(shape, seed=3), make_character(shape, seed=3)
    assert torch.equal(a.vertices, b.vertices) and torch.equal(a.faces, b.faces) and torch.equal(a.weights, b.weights)
    c = make_character(shape, seed=4)  # the seed varies details of the mesh, not the skeleton
    assert not (c.vertices.shape == a.vertices.shape and torch.equal(c.vertices, a.vertices))
    assert torch.equal(c.skeleton.offsets, a.skeleton.offsets)
    assert torch.equal(a.skeleton.offsets, make_skeleton(shape).offsets)


def test_random_and_extreme_shapes_build():
    extremes = [
        BodyShape(**{k: hi for k, (lo, hi) in BodyShape.LIMITS.items()}),
        BodyShape(**{k: lo for k, (lo, hi) in BodyShape.LIMITS.items()}),
        BodyShape(limb_thickness=1.9, hip_width=0.7, leg_ratio=0.6, head_scale=2.0),
    ]
    for shape in [BodyShape.random(101), *extremes]:
        c = make_character(shape, seed=1)
        assert c.to_trimesh().is_watertight
        assert 3000 <= c.num_vertices <= 15000
        assert (torch.bincount(c.parts, minlength=6) > 50).all()


# ------------------------------------------------------------------------------- body separations


def test_arms_are_separate_from_the_torso(population):
    for c in population:
        V, W, parts, J = c.vertices.numpy(), c.weights.numpy(), c.parts.numpy(), c.rest_joints.numpy()
        torso = cKDTree(V[parts == PART_INDEX["torso"]])
        for side, sign in (("Left", 1), ("Right", -1)):
            shoulder, elbow = J[JI[f"{side}Arm"]], J[JI[f"{side}ForeArm"]]
            x0 = sign * shoulder[0] + 0.3 * abs(elbow[0] - shoulder[0])
            beyond = (sign * V[:, 0] > x0) & (V[:, 1] > J[JI["Spine2"], 1])
            # everything out there belongs to the arm ...
            assert (parts[beyond] == PART_INDEX[f"{side.lower()}_arm"]).all(), c.name
            # ... stays within the arm's girth of the arm axis (no web of skin down to the torso) ...
            radial = np.hypot(V[beyond, 1] - shoulder[1], V[beyond, 2] - shoulder[2])
            upper_r = np.percentile(radial[sign * V[beyond, 0] < sign * elbow[0]], 95)
            assert radial[sign * V[beyond, 0] < sign * elbow[0]].max() < 1.3 * upper_r
            # ... and the upper arm and forearm skin is clear of the torso skin
            dominant = np.isin(W.argmax(1), [JI[f"{side}Arm"], JI[f"{side}ForeArm"]]) & beyond
            assert torso.query(V[dominant])[0].min() > 1.0, c.name


def test_legs_are_separate_below_the_crotch(population):
    for c in population:
        V, F, J = c.vertices.numpy(), c.faces.numpy(), c.rest_joints.numpy()
        knee, hip = J[JI["LeftLeg"], 1], J[JI["LeftUpLeg"], 1]
        midline = V[(np.abs(V[:, 0]) < 0.01 * c.height) & (V[:, 1] > knee)]
        crotch = midline[:, 1].min()
        assert crotch > knee + 0.5 * (hip - knee), c.name  # the legs are not fused down the thighs
        tri = V[F]
        below = tri[:, :, 1].max(1) < crotch - 0.01 * c.height
        straddle = (tri[:, :, 0].min(1) < 0) & (tri[:, :, 0].max(1) > 0)
        assert not (below & straddle).any(), c.name  # no skin joins left and right below the crotch


def test_hands_are_distinct(population):
    for c in population:
        V, W, parts, J = c.vertices.numpy(), c.weights.numpy(), c.parts.numpy(), c.rest_joints.numpy()
        for side, sign in (("Left", 1), ("Right", -1)):
            wrist = J[JI[f"{side}Hand"]]
            length = np.abs(V[:, 0]).max() - abs(wrist[0])
            x = sign * V[:, 0] - abs(wrist[0])
            palm = V[(x > 0.3 * length) & (x < 0.6 * length)]
            forearm = V[(x > -0.2 * length) & (x < -0.05 * length)]
            assert np.ptp(palm[:, 2]) > 1.3 * np.ptp(forearm[:, 2]), c.name  # wider than the wrist
            assert np.ptp(palm[:, 1]) < 0.6 * np.ptp(palm[:, 2]), c.name  # flattened
            hand = x > 0.15 * length
            assert (W[hand].argmax(1) == JI[f"{side}Hand"]).mean() > 0.97
            others = V[parts != PART_INDEX[f"{side.lower()}_arm"]]
            assert cKDTree(others).query(V[hand])[0].min() > 0.2 * c.height  # touches nothing


# ------------------------------------------------------------------------------------------ skinning


def test_rest_pose_lbs_reproduces_the_mesh(population):
    for c in population[:3]:
        posed = _posed(c, {})
        assert torch.allclose(posed, c.vertices, atol=1e-3)


def _bones(shape, J):
    """(driving joint, start, end) of every bone, leaves ending at the layout's implied ends."""
    ends = body_layout(shape).ends
    kids = children_of(CANONICAL_PARENTS)
    out = []
    for j, name in enumerate(CANONICAL_JOINTS):
        out += [(j, J[j], J[k]) for k in kids[j]] or [(j, J[j], ends[name])]
    return out


@pytest.mark.parametrize("index", [0, 1, 2, 3, 5])  # average, skinny, obese, child, cartoon
def test_mid_bone_vertices_are_driven_by_the_bone(population, index):
    c = population[index]
    shape = PRESETS[list(PRESETS)[index]]
    V, am, J = c.vertices.numpy().astype(np.float64), c.weights.numpy().argmax(1), c.rest_joints.numpy()
    bones = _bones(shape, J.astype(np.float64))
    dist, param = [], []
    for _, a, b in bones:
        ab = b - a
        t = (V - a) @ ab / (ab @ ab)
        dist.append(np.linalg.norm(V - (a + np.clip(t, 0, 1)[:, None] * ab), axis=1))
        param.append(t)
    dist, param = np.stack(dist, 1), np.stack(param, 1)
    nearest = dist.argmin(1)
    for i, (j, a, b) in enumerate(bones):
        sel = (nearest == i) & (param[:, i] > 0.3) & (param[:, i] < 0.7)
        if CANONICAL_JOINTS[j] == "Neck":
            sel &= V[:, 2] < a[2]  # the nape: the jaw overhangs the front of the neck
        assert sel.sum() >= 3, (c.name, CANONICAL_JOINTS[j])
        sel &= dist[:, i] <= 1.3 * np.percentile(dist[sel, i], 10)  # the skin right around the bone
        frac = (am[sel] == j).mean()
        assert frac >= 0.8, (c.name, CANONICAL_JOINTS[j], frac)


def test_weights_are_smooth_across_the_elbow(average):
    V, W, J = average.vertices.numpy(), average.weights.numpy(), average.rest_joints.numpy()
    elbow, wrist = J[JI["LeftForeArm"]], J[JI["LeftHand"]]
    upper = np.linalg.norm(elbow - J[JI["LeftArm"]])
    x = V[:, 0] - elbow[0]
    ring = lambda lo, hi: (x > lo * upper) & (x < hi * upper) & (np.abs(V[:, 1] - elbow[1]) < 0.2 * upper)  # noqa
    w_fore = W[:, JI["LeftForeArm"]]
    profile = [w_fore[ring(lo, lo + 0.1)].mean() for lo in np.arange(-0.4, 0.4, 0.1)]
    assert profile[0] < 0.1 and profile[-1] > 0.9
    assert (np.diff(profile) > -0.02).all() and np.max(np.diff(profile)) < 0.6  # monotone, no step
    assert wrist[0] > elbow[0]


def test_left_arm_down_pose(population):
    for c in population[:4]:
        posed = _posed(c, {"LeftArm": _rot_z(-60.0)})  # the left arm rotates down towards the hip
        assert torch.isfinite(posed).all()
        moved = (posed - c.vertices).norm(dim=1).numpy()
        V, parts, J = c.vertices.numpy(), c.parts.numpy(), c.rest_joints.numpy()
        torso = parts == PART_INDEX["torso"]
        shoulder = J[JI["LeftArm"]]
        upper = np.linalg.norm(J[JI["LeftForeArm"]] - shoulder)
        far = np.linalg.norm(V - shoulder, axis=1) > 0.5 * upper
        assert moved[torso & far].max() < 1e-3, c.name  # the torso stays put away from the shoulder
        assert (moved[torso] < 1e-3).mean() > 0.95
        assert moved[parts == PART_INDEX["right_arm"]].max() < 1e-3
        assert moved[parts == PART_INDEX["head"]].max() < 1e-3
        hand = parts == PART_INDEX["left_arm"]
        hand &= V[:, 0] > J[JI["LeftHand"], 0]
        drop = (V[hand, 1] - posed.numpy()[hand, 1]).mean()
        reach = J[JI["LeftHand"], 0] - shoulder[0]
        assert drop > 0.8 * reach * math.sin(math.radians(60)), c.name  # the hand went down
