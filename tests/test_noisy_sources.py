"""Noisy sources (issue 8): the diagnosis, the clean-target field, the penetration terms, the recipes."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

import meshret
from meshret.character import Character
from meshret.config import diff_keys, load_recipe, to_plain
from meshret.diagnosis import diagnose
from meshret.losses import penetration_penalty
from meshret.motion import Motion
from meshret.rotations import matrix_to_6d
from meshret.skeleton import JOINT_INDEX, PART_INDEX, canonical_skeleton
from tests.conftest import shared_path

HALF = np.array([10.0, 15.0, 5.0])  # torso box half-extents, cm (the front face is z = +5)
RADIUS = 3.0  # the hand sphere


def _torso_and_hand(depth: float) -> tuple[Character, np.ndarray]:
    """A torso box (Hips) and a hand sphere (LeftHand) pushed ``depth`` cm through the box's front face.

    Returns the character and the analytic inside flags of the sphere's vertices (the box test).
    """
    box = trimesh.creation.box(extents=2 * HALF)
    for _ in range(3):
        box = box.subdivide()
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=RADIUS)
    sv = sphere.vertices + np.array([0.0, 0.0, HALF[2] + RADIUS - depth])
    verts = np.concatenate([box.vertices, sv]).astype(np.float32)
    faces = np.concatenate([box.faces, sphere.faces + len(box.vertices)])
    nb = len(box.vertices)
    parts = np.concatenate([np.full(nb, PART_INDEX["torso"]), np.full(len(sv), PART_INDEX["left_arm"])])
    weights = np.zeros((len(verts), 22), dtype=np.float32)
    weights[:nb, JOINT_INDEX["Hips"]] = 1.0
    weights[nb:, JOINT_INDEX["LeftHand"]] = 1.0
    skeleton = canonical_skeleton(torch.zeros(22, 3))
    ch = Character("torso_box", verts, faces, skeleton, weights, parts, arm_radius=RADIUS)
    assert np.abs(sv[:, 2] - HALF[2]).min() > 0.03, "no sphere vertex may sit on the front face"
    return ch, np.all(np.abs(sv) < HALF, axis=1)


def _still(frames: int = 3) -> Motion:
    rot = matrix_to_6d(torch.eye(3).expand(frames, 22, 3, 3))
    return Motion(root=torch.zeros(frames, 3), rotations=rot, fps=30.0, name="still")


@pytest.mark.parametrize("depth", [1.37, 3.6])
def test_diagnosis_matches_a_hand_sphere_in_a_torso_box(depth):
    ch, inside = _torso_and_hand(depth)
    d = diagnose(ch, _still())
    assert d.ratio[0].item() == pytest.approx(inside.mean(), abs=1e-6)
    # deepest vertex: ``depth`` behind the front face (nearest body vertex, the box grid is 1.25 cm)
    assert depth - 0.05 <= d.max_depth[0].item() <= depth + 1.0
    assert d.penetrating
    clear, _ = _torso_and_hand(-1.1)  # 1 cm in front of the face: nothing inside
    dc = diagnose(clear, _still())
    assert dc.ratio.max().item() == 0.0 and dc.max_depth.max().item() == 0.0 and not dc.penetrating


@pytest.mark.slow
def test_diagnosis_flags_mousey_angry():
    mousey = meshret.load_character(shared_path("mixamo", "characters", "Mousey.npz"))
    angry = meshret.load_motion(shared_path("mixamo", "motions", "Mousey", "Angry.bvh"))
    d = diagnose(mousey, angry, step=40)
    assert d.penetrating and d.summary()["mean_ratio"] > 0.3


@pytest.mark.slow
def test_diagnosis_does_not_flag_a_generated_clap():
    from meshret.procedural.actions import plan
    from meshret.procedural.bodies import make_character
    from meshret.procedural.solve import BodyModel
    from meshret.procedural.synth import synthesize

    body = make_character("average", seed=0, name="average")
    clap = synthesize(BodyModel(body), plan("clap", 0)).motion
    dc = diagnose(body, clap, step=4)
    assert not dc.penetrating and dc.summary()["max_ratio"] < 0.01


def _plane_scene(z: float):
    """Body sensors on the plane z = 0 (normals +z), one arm point at height ``z``."""
    g = torch.linspace(-4, 4, 9)
    surf = torch.stack(torch.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    surf = torch.cat([surf, torch.zeros(len(surf), 1)], 1)[None, None]  # (1, 1, N, 3)
    normals = torch.tensor([0.0, 0.0, 1.0]).expand_as(surf)
    point = torch.tensor([[[[0.3, -0.2, z]]]], requires_grad=True)  # (1, 1, 1, 3)
    return point, surf, normals


def test_penetration_loss_zero_outside_positive_inside_with_an_outward_gradient():
    radius = torch.tensor([2.0])
    for z in (0.5, 3.0, 10.0):  # arms away from the body
        p, s, n = _plane_scene(z)
        assert penetration_penalty(p, s, n, radius).item() == 0.0
    p, s, n = _plane_scene(-1.0)  # 1 cm inside
    loss = penetration_penalty(p, s, n, radius)
    assert loss.item() == pytest.approx(1.0 / 4.0)  # relu(0 - (-1))^2 / R^2
    loss.backward()
    step = -p.grad[0, 0, 0]
    assert step[2] > 0 and step[:2].abs().max() < 1e-6  # descent moves the point out along the normal


def test_fast_body_query_is_the_box_distance_and_pushes_the_hand_out():
    """The refinement's push-out query (meshret.body_sdf) on a hand sphere sunk in a torso box: its signed
    distance is the box's analytic one, and its gradient moves the hand out through the front face
    while the body, the fixed reference, gets none."""
    from meshret.body_sdf import build_body_sdf

    ch, inside = _torso_and_hand(3.6)
    sdf = build_body_sdf(ch, voxel=0.5)
    hand = ch.vertices[ch.parts == PART_INDEX["left_arm"]]
    q = np.abs(hand.numpy()) - HALF  # analytic box signed distance
    truth = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)
    A_R = torch.eye(3).expand(1, 22, 3, 3).clone()
    A_t = torch.zeros(1, 22, 3, requires_grad=True)
    from meshret.kinematics import expand_points, lbs_points

    x = lbs_points(expand_points(hand, ch.weights[ch.parts == PART_INDEX["left_arm"]]), A_R, A_t)
    s = sdf.query(x, A_R.detach(), A_t.detach())[0]
    assert ((s < 0).numpy() == inside).mean() == 1.0
    assert np.abs(s.detach().numpy() - truth).max() < 0.3
    torch.relu(0.5 - s).sum().backward()
    step = -A_t.grad[0, JOINT_INDEX["LeftHand"]]
    assert step[2] > 0 and step[2] > 10 * step[:2].abs().max()  # out through the front face
    assert A_t.grad[0, JOINT_INDEX["Hips"]].abs().max() == 0


def test_clean_field_turns_sinking_pairs_into_contact():
    from meshret.fields.clean import clean_field, penetrating_pairs
    from meshret.registry import FIELDS
    from meshret.sensors import extract_sensors, pose_sensors
    from meshret.skeleton import CANONICAL_PARENTS

    mousey = meshret.load_character(shared_path("mixamo", "characters", "Mousey.npz"))
    angry = meshret.load_motion(shared_path("mixamo", "motions", "Mousey", "Angry.bvh")).resample(30).slice(100, 104)
    S = extract_sensors(mousey)
    posed = pose_sensors(S.as_tensor()[None], S.weights[None], angry.matrices()[None], angry.root[None],
                         mousey.skeleton.offsets[None], CANONICAL_PARENTS)
    field_type = FIELDS.get("dmi")
    f = field_type(L=8)
    valid = S.valid[None]
    value = f(posed, valid, coords=S.coords, parts=S.part, height=torch.tensor([mousey.height]))
    reach = torch.tensor([2 * mousey.arm_radius])
    cleaned = clean_field(value, posed, reach, margin=0.3)
    n_pen = 0
    for name, g in value.items():
        pen = penetrating_pairs(posed, g, reach)
        n_pen += int(pen.sum())
        c = cleaned[name]
        assert torch.equal(c.values[~pen], g.values[~pen])  # everything else untouched
        assert (c.values[..., 0][pen] >= 0.3 - 1e-6).all()  # the normal component now says "in front"
        assert torch.equal(c.values[..., 1:][pen], g.values[..., 1:][pen])  # tangential and semantic kept
        assert (g.values[..., 0][pen] < 0.3).any()
    assert n_pen > 0  # Angry's hands really are behind the torso surface here


@pytest.mark.parametrize("override,changed", [("field.clean=true", {"field.clean"}),
                                              ("+losses.penetration={type:penetration,weight:1.0}",
                                               {"losses.penetration"})])
def test_clean_and_penetration_options_change_only_their_keys(override, changed):
    base = to_plain(load_recipe("meshret"))
    assert base["field"].get("clean", False) is False and "penetration" not in base["losses"]
    varied = to_plain(load_recipe("meshret", [override]))
    assert diff_keys(base, varied) == changed
