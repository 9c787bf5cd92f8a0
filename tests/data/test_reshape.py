"""Reshaped bodies: the rest mesh scaled about its bones, checked against analytic cylinders and real files."""

import numpy as np
import pytest
import torch

from meshret.character import Character
from meshret.data.reshape import GirthScales, closest_on_segments, draw_shapes, reshape_character
from meshret.errors import ConfigError
from meshret.skeleton import JOINT_INDEX, NUM_JOINTS, canonical_skeleton

from ..conftest import shared_path


def _t_pose_offsets() -> torch.Tensor:
    """(22, 3) offsets of a simple T pose, cm: spine straight up the y axis, arms along x."""
    off = torch.zeros(NUM_JOINTS, 3)
    up = {"Spine": 10, "Spine1": 10, "Spine2": 10, "Neck": 15, "Head": 10}
    off[0] = torch.tensor([0.0, 100.0, 0.0])
    for n, h in up.items():
        off[JOINT_INDEX[n]] = torch.tensor([0.0, float(h), 0.0])
    for side, s in (("Left", 1.0), ("Right", -1.0)):
        off[JOINT_INDEX[f"{side}UpLeg"]] = torch.tensor([10 * s, -5.0, 0.0])
        off[JOINT_INDEX[f"{side}Leg"]] = torch.tensor([0.0, -45.0, 0.0])
        off[JOINT_INDEX[f"{side}Foot"]] = torch.tensor([0.0, -45.0, 0.0])
        off[JOINT_INDEX[f"{side}ToeBase"]] = torch.tensor([0.0, -5.0, 10.0])
        off[JOINT_INDEX[f"{side}Shoulder"]] = torch.tensor([5 * s, 5.0, 0.0])
        off[JOINT_INDEX[f"{side}Arm"]] = torch.tensor([10 * s, 0.0, 0.0])
        off[JOINT_INDEX[f"{side}ForeArm"]] = torch.tensor([25 * s, 0.0, 0.0])
        off[JOINT_INDEX[f"{side}Hand"]] = torch.tensor([25 * s, 0.0, 0.0])
    return off


def _cylinder_character(joint: str, radius: float, y0: float, y1: float, weights_of=None) -> Character:
    """A ring of vertices (a cylinder without caps) about the vertical segment of ``joint`` (Spine:
    y 110-120 cm), every vertex skinned to ``joint`` (or as ``weights_of`` says)."""
    sk = canonical_skeleton(_t_pose_offsets())
    a = torch.linspace(0, 2 * np.pi, 33)[:-1]
    ys = torch.linspace(y0, y1, 5)
    ring = torch.stack([radius * torch.cos(a), torch.zeros_like(a), radius * torch.sin(a)], 1)
    v = torch.cat([ring + torch.tensor([0.0, float(y), 0.0]) for y in ys])
    n = len(a)
    faces = []
    for k in range(len(ys) - 1):
        for i in range(n):
            p, q = k * n + i, k * n + (i + 1) % n
            faces += [[p, q, q + n], [p, q + n, p + n]]
    w = torch.zeros(v.shape[0], NUM_JOINTS)
    if weights_of is None:
        w[:, JOINT_INDEX[joint]] = 1.0
    else:
        for name, share in weights_of.items():
            w[:, JOINT_INDEX[name]] = share
    return Character("cyl", v, torch.tensor(faces), sk, w)


def test_identity_shape_leaves_the_mesh_exactly():
    c = _cylinder_character("Spine", 12.0, 111.0, 119.0)
    r = reshape_character(c, GirthScales(), "same")
    assert torch.equal(r.vertices, c.vertices)


def test_belly_depth_and_width_scale_the_cylinder_about_the_spine_axis():
    """A cylinder of radius 12 about the Spine's segment (x = z = 0): depth 1.5 (along the facing, +z)
    makes an ellipse of semi-axes 12 (x) and 18 (z), heights kept."""
    c = _cylinder_character("Spine", 12.0, 111.0, 119.0)
    r = reshape_character(c, GirthScales(belly_depth=1.5, belly_width=0.8), "belly")
    v0, v1 = c.vertices, r.vertices
    assert torch.allclose(v1[:, 1], v0[:, 1], atol=1e-5)
    assert torch.allclose(v1[:, 2], 1.5 * v0[:, 2], atol=1e-4)
    assert torch.allclose(v1[:, 0], 0.8 * v0[:, 0], atol=1e-4)
    assert float(v1[:, 2].max()) == pytest.approx(18.0, abs=1e-3)


def test_the_chest_and_the_belly_take_their_own_factors_and_blend_by_weight():
    """Vertices half Spine1 (belly), half Spine2 (chest): their radial offset is scaled by the mean of
    the two factors (both segments share the axis x = z = 0)."""
    c = _cylinder_character("Spine1", 10.0, 122.0, 128.0, weights_of={"Spine1": 0.5, "Spine2": 0.5})
    r = reshape_character(c, GirthScales(belly_depth=1.6, chest_depth=1.2), "blend")
    assert torch.allclose(r.vertices[:, 2], 1.4 * c.vertices[:, 2], atol=1e-4)
    assert torch.allclose(r.vertices[:, 0], c.vertices[:, 0], atol=1e-5)


def test_an_arm_cylinder_thickens_uniformly_about_the_forearm():
    """A ring about the left forearm's segment (x 40-65 cm at y 135): arms 1.25 scales the offset from
    the axis by 1.25, positions along the bone kept."""
    sk = canonical_skeleton(_t_pose_offsets())
    rest = sk.rest_positions
    a, b = rest[JOINT_INDEX["LeftForeArm"]], rest[JOINT_INDEX["LeftHand"]]
    ang = torch.linspace(0, 2 * np.pi, 17)[:-1]
    xs = torch.linspace(float(a[0]) + 2, float(b[0]) - 2, 4)
    v = torch.cat([torch.stack([torch.full_like(ang, float(x)), a[1] + 4 * torch.cos(ang), a[2] + 4 * torch.sin(ang)], 1)
                   for x in xs])
    w = torch.zeros(v.shape[0], NUM_JOINTS)
    w[:, JOINT_INDEX["LeftForeArm"]] = 1.0
    c = Character("arm", v, torch.zeros(0, 3, dtype=torch.int64), sk, w)
    r = reshape_character(c, GirthScales(arms=1.25, belly_depth=1.5), "arm")
    axis = torch.stack([v[:, 0], a[1].expand(len(v)), a[2].expand(len(v))], 1)
    assert torch.allclose(r.vertices - axis, 1.25 * (v - axis), atol=1e-4)
    assert r.arm_radius == pytest.approx(1.25 * c.arm_radius, rel=1e-4)


def test_closest_points_on_segments_clamp_to_the_ends():
    s, e = torch.tensor([[0.0, 0.0, 0.0]]), torch.tensor([[0.0, 10.0, 0.0]])
    p = torch.tensor([[3.0, 5.0, 0.0], [0.0, -4.0, 2.0], [1.0, 14.0, 0.0]])
    c = closest_on_segments(p, s, e)[:, 0]
    assert torch.allclose(c, torch.tensor([[0.0, 5.0, 0.0], [0.0, 0.0, 0.0], [0.0, 10.0, 0.0]]))


def test_draw_shapes_is_seeded_and_within_the_ranges():
    a, b = draw_shapes(20, 3), draw_shapes(20, 3)
    assert a == b and a != draw_shapes(20, 4)
    for s in a:
        assert 0.9 <= s.belly_depth <= 1.6 and 0.9 <= s.chest_depth <= 1.35 and 0.85 <= s.arms <= 1.3


def test_reshaped_dataset_on_real_mixamo_characters(tmp_path):
    """The ``reshaped`` part on two real characters: new names, no clips, the original's skeleton and
    faces, a deeper belly (the torso's extent along +z grows), and the same sensors' count."""
    from meshret.data.library import combined

    root = shared_path("mixamo")
    lib = combined([{"type": "mixamo_folder", "root": str(root), "characters": ["Mousey", "Castle_Guard"]},
                    {"type": "reshaped", "of": ["Mousey"], "variants": 2, "seed": 1,
                     "ranges": {"belly_depth": [1.4, 1.5]}}])
    assert [n for n in lib.character_names if "~" in n] == ["Mousey~0", "Mousey~1"]
    assert all(c.character in ("Mousey", "Castle_Guard") for c in lib.clips) and lib.clips
    orig, new = lib.characters["Mousey"], lib.characters["Mousey~0"]
    assert torch.equal(new.skeleton.offsets, orig.skeleton.offsets) and torch.equal(new.faces, orig.faces)
    # vertices at least 80 % on the belly's joints (none of Mousey's is wholly on them): the front of the
    # belly moves out by about the factor (the rest of the weight on joints kept)
    belly = (orig.weights[:, [JOINT_INDEX[n] for n in ("Hips", "Spine", "Spine1")]].sum(1) > 0.8)
    front0 = float(orig.vertices[belly, 2].max() - orig.rest_joints[0, 2])
    front1 = float(new.vertices[belly, 2].max() - orig.rest_joints[0, 2])
    assert 1.25 * front0 < front1 < 1.5 * front0
    assert new.digest() != orig.digest()


def test_reshaped_names_a_missing_character():
    from meshret.data.library import combined

    root = shared_path("mixamo")
    with pytest.raises(ConfigError, match=r"reshaped\.of: characters \['Nobody'\]"):
        combined([{"type": "mixamo_folder", "root": str(root), "characters": ["Mousey"]},
                  {"type": "reshaped", "of": ["Nobody"]}])
    with pytest.raises(ConfigError, match=r"reshaped\.ranges"):
        combined([{"type": "mixamo_folder", "root": str(root), "characters": ["Mousey"]},
                  {"type": "reshaped", "of": ["Mousey"], "ranges": {"belly": [1, 2]}}])
