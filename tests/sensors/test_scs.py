"""Sensor layouts and SCS extraction: analytic cylinder, generated bodies, every Mixamo character, semantics, caching."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import meshret
from meshret.errors import ConfigError
from meshret.registry import SENSOR_LAYOUTS
from meshret.sensors import BONE_INDEX, BONES, Association, GridLayout, SensorLayout, extract_sensors
from meshret.sensors import scs
from meshret.sensors.layouts import as_layout
from meshret.sensors.raycast import EmbreeRays, mesh_query
from meshret.sensors.scs import sensor_rays
from meshret.skeleton import PART_INDEX
from tests.conftest import mixamo_characters
from tests.sensors.synthetic import CYL_RADIUS, CYL_SEGMENTS, GENERATED, character, cylinder_character

ARM = BONE_INDEX["LeftArm"]


def _index(sensors, bone, l, phi):
    c = sensors.coords
    hit = (c[:, 0] == bone) & ((c[:, 1] - l).abs() < 1e-6) & ((c[:, 2] - phi).abs() < 1e-5)
    return int(torch.nonzero(hit).squeeze())


def _radial(points, a, axis):
    rel = points.double() - a
    return rel - (rel @ axis)[:, None] * axis


# ---------------------------------------------------------------------------------------------------- layouts


def test_paper_layouts_sizes_and_order():
    paper = SENSOR_LAYOUTS.build({"type": "paper"})
    assert paper.num_sensors == 288 and paper.num_bones == 18 == len(BONES)
    c = paper.coords()
    assert c.shape == (288, 3) and c.dtype == torch.float32
    assert c[:16, 0].eq(0).all() and c[16, 0] == 1  # bone-major
    assert torch.allclose(c[:4, 2], torch.tensor([0, .5 * math.pi, math.pi, 1.5 * math.pi]))
    assert SENSOR_LAYOUTS.build({"type": "phi_half"}).num_sensors == 144
    assert SENSOR_LAYOUTS.build("l_half").num_sensors == 144
    counts = torch.bincount(paper.parts(), minlength=6)
    assert counts[PART_INDEX["torso"]] == 96 and counts[PART_INDEX["head"]] == 32
    assert counts[PART_INDEX["left_arm"]] == 48 and counts[PART_INDEX["left_leg"]] == 32


def test_grid_custom_and_user_layouts():
    g = SENSOR_LAYOUTS.build({"type": "grid", "bones": ["LeftArm", "RightArm"], "ls": [0.5], "n_phi": 8})
    assert g.num_sensors == 16 and g.num_bones == 2
    c = SENSOR_LAYOUTS.build({"type": "custom", "coords": [[0, 0.5, 0.0], [1, 0.25, 3.0]], "bones": ["Spine", "Neck"]})
    assert c.parts().tolist() == [PART_INDEX["torso"], PART_INDEX["head"]]
    assert g.key != SENSOR_LAYOUTS.build("paper").key

    @SENSOR_LAYOUTS.register("test_two_sensors", override=True)
    class TwoSensors(SensorLayout):
        def __init__(self, phi: float = 0.0):
            super().__init__(bones=["LeftForeArm"], name="test_two")
            self.phi = phi

        def coords(self):
            return torch.tensor([[0, 0.25, self.phi], [0, 0.75, self.phi]])

    lay = SENSOR_LAYOUTS.build({"type": "test_two_sensors", "phi": 1.0})
    assert lay.num_sensors == 2 and lay.parts().tolist() == [PART_INDEX["left_arm"]] * 2


def test_layout_config_errors():
    with pytest.raises(ConfigError, match="paper"):
        SENSOR_LAYOUTS.build({"type": "papr"})
    with pytest.raises(ConfigError, match="ls"):
        SENSOR_LAYOUTS.build({"type": "grid", "lss": [0.5]})
    with pytest.raises(ConfigError, match="LeftArm"):
        SENSOR_LAYOUTS.build({"type": "grid", "bones": ["LeftArn"]})


# ---------------------------------------------------------------------------------------------------- cylinder


def _check_frames(frames):
    eye = torch.eye(3, dtype=torch.float64)
    f = frames.double()
    assert torch.allclose(f @ f.transpose(-1, -2), eye.expand_as(f), atol=1e-5)
    assert torch.allclose(torch.linalg.det(f), torch.ones(len(f), dtype=torch.float64), atol=1e-5)


def test_cylinder_sensors_lie_on_the_facets():
    ch = cylinder_character()
    s = extract_sensors(ch, cache=False)
    rest = ch.rest_joints.double()
    a, b = rest[15], rest[16]
    axis = (b - a) / (b - a).norm()
    sel = s.bone == ARM
    assert s.valid[sel].all(), "every ray of the cylinder's own bone must hit it"
    p, fr = s.points[sel], s.frames[sel]
    radial = _radial(p, a, axis)
    # the paper's φ hit facet centres: exactly the apothem from the axis
    assert torch.allclose(radial.norm(dim=1), torch.full((16,), CYL_RADIUS, dtype=torch.float64),
                          rtol=0, atol=1e-4 * CYL_RADIUS)
    n = fr[:, 0].double()
    assert torch.allclose(n, radial / radial.norm(dim=1, keepdim=True), atol=1e-5)  # radial normal
    assert torch.allclose(fr[:, 1].double(), axis.expand(16, 3), atol=1e-5)  # tangent = bone direction
    _check_frames(fr)
    # φ = 0 faces forward (+Z), φ = π/2 is d_forward × d_bone = +Z × +X = +Y
    assert n[0, 2] > 0.999 and n[1, 1] > 0.999
    assert torch.allclose(s.weights[sel], torch.eye(22)[15].expand(16, 22))


def test_cylinder_off_centre_rays_hit_the_chord():
    """φ between facet centres: the hit lies on the flat facet, at apothem / cos(Δθ) from the axis."""
    ch = cylinder_character()
    lay = GridLayout(bones=["LeftArm"], ls=(0.1, 0.3, 0.6, 0.9), n_phi=7, name="cyl_off")
    s = extract_sensors(ch, lay, cache=False)
    assert s.valid.all()
    rest = ch.rest_joints.double()
    a, b = rest[15], rest[16]
    axis = (b - a) / (b - a).norm()
    phi = s.coords[:, 2].double()
    step = 2 * math.pi / CYL_SEGMENTS
    dtheta = phi - torch.round(phi / step) * step  # angle to the nearest facet centre
    expected = CYL_RADIUS / torch.cos(dtheta)
    radial = _radial(s.points, a, axis)
    assert torch.allclose(radial.norm(dim=1), expected, rtol=0, atol=1e-4 * CYL_RADIUS)
    # interpolated vertex normals on a prism are the radial direction of the hit point (exact in exact
    # arithmetic; the float32 vertices, ~1e-5 cm off at x ≈ 140 cm, tilt the 0.3 cm wide facets by ~1e-5)
    assert torch.allclose(s.frames[:, 0].double(), radial / radial.norm(dim=1, keepdim=True), atol=1e-4)
    _check_frames(s.frames)


def test_misses_are_invalid_zeros_not_errors():
    ch = cylinder_character()
    s = extract_sensors(ch, cache=False)
    inv = ~s.valid
    assert inv.sum() > 200  # the cylinder is the left upper arm only
    t = s.as_tensor()
    assert t.shape == (288, 4, 3) and t[inv].abs().sum() == 0 and s.weights[inv].abs().sum() == 0
    empty = meshret.Character("empty", ch.vertices, torch.zeros(0, 3, dtype=torch.long), ch.skeleton, ch.weights)
    assert extract_sensors(empty, cache=False).num_valid == 0


def test_embree_is_used():
    pytest.importorskip("embreex")
    q = mesh_query(cylinder_character())
    assert q.uses_embree and isinstance(q.intersector, EmbreeRays)


def _trimesh_hits(q, origin, direction):
    import trimesh
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    mesh = trimesh.Trimesh(q.vertices, q.faces, process=False)
    mesh.face_normals = q.face_normals
    return RayMeshIntersector(mesh).intersects_location(origin, direction, multiple_hits=True)


@pytest.mark.parametrize("name", ["cylinder", "Warrok_W_Kurniawan", "Mousey"])
def test_direct_embree_hits_are_trimesh_hits(name):
    """EmbreeRays is trimesh's multi-hit loop without trimesh's imports: every hit (location, ray,
    triangle) equals what trimesh's embree intersector returns for the layout's rays."""
    pytest.importorskip("embreex")
    if name == "cylinder":
        ch = cylinder_character()
    else:
        from tests.conftest import shared_path

        ch = meshret.load_character(shared_path("mixamo", "characters", f"{name}.npz"))
    q = mesh_query(ch)
    origin, direction, _ = (x.numpy() for x in scs.sensor_rays(ch, as_layout("paper")))
    loc, ray, tri = q.cast(origin, direction)
    ref_loc, ref_ray, ref_tri = _trimesh_hits(q, origin, direction)
    assert len(ray) > 20  # the cylinder (one arm bone) has 32 hits, a Mixamo body thousands
    np.testing.assert_array_equal(ray, ref_ray)
    np.testing.assert_array_equal(tri, ref_tri)
    np.testing.assert_array_equal(loc, ref_loc)


def test_forward_parallel_bone_falls_back_to_up():
    ch = cylinder_character()
    foot = GridLayout(bones=[{"name": "LeftFoot", "parent": "LeftFoot", "child": "LeftToeBase", "part": "left_leg"}],
                      ls=(0.5,), phis=(0.0,), name="foot")
    o, d, db = sensor_rays(ch, foot)
    assert torch.isfinite(d).all() and abs(float((d * db).sum())) < 1e-9 and float(d[0, 1]) > 0.5


# ---------------------------------------------------------------------------------------------------- caching


def test_cache_memory_and_disk(monkeypatch, tmp_path):
    monkeypatch.setenv("MESHRET_CACHE", str(tmp_path))
    scs.clear_memory_cache()
    ch = cylinder_character()
    s1 = extract_sensors(ch)
    files = list(tmp_path.glob(f"{ch.digest()}-paper-*.pt"))
    assert len(files) == 1 and not list(tmp_path.glob("*.tmp"))
    assert extract_sensors(ch) is s1  # memory
    scs.clear_memory_cache()
    calls = []
    monkeypatch.setattr(scs, "_extract", lambda *a: calls.append(a))
    s2 = extract_sensors(ch)  # disk
    assert not calls and torch.equal(s2.points, s1.points) and torch.equal(s2.valid, s1.valid)
    assert torch.load(files[0], weights_only=True)["layout"] == s1.layout
    monkeypatch.undo()
    monkeypatch.setenv("MESHRET_CACHE", str(tmp_path))
    files[0].write_bytes(b"corrupt")
    scs.clear_memory_cache()
    s3 = extract_sensors(ch)  # recomputed and rewritten
    assert torch.equal(s3.points, s1.points)
    other = extract_sensors(ch, association=Association(threshold=0.3))
    assert other is not s3 and len(list(tmp_path.glob("*.pt"))) == 2


# ---------------------------------------------------------------------------------------------------- bodies


@pytest.mark.parametrize("name", [f"generated:{p}" for p in GENERATED] + mixamo_characters())
def test_paper_sensors(name):
    """Generated bodies (no data needed; measured 264-268 of 288 valid) and every shared Mixamo character."""
    ch = character(name)
    s = extract_sensors(ch, "paper")
    assert s.num_sensors == 288
    assert s.num_valid >= 0.9 * 288, f"{name}: only {s.num_valid}/288 valid sensors"
    v = s.valid
    assert torch.allclose(s.weights[v].sum(1), torch.ones(int(v.sum())), atol=1e-5)
    assert (s.weights >= 0).all() and s.weights[~v].abs().sum() == 0
    _check_frames(s.frames[v])
    o, d, _ = sensor_rays(ch, "paper")
    # outward normals: the ray leaves the surface at the hit (its face normal is along the ray); the
    # smooth normal may tilt past 90° at a grazing hit on a crease (AJ: 2 sensors, cos −0.12)
    nd = (s.frames[v, 0].double() * d[v]).sum(-1)
    assert (nd > -0.5).all() and (nd > 0).float().mean() > 0.98
    # every valid sensor on its own side of the body for left/right bones
    x = s.points[v, 0] - ch.rest_joints[0, 0]
    part = s.part[v]
    for side, sign in (("left", 1), ("right", -1)):
        on_side = torch.isin(part, torch.tensor([PART_INDEX[f"{side}_arm"], PART_INDEX[f"{side}_leg"]]))
        assert (sign * x[on_side] >= 0).all()


@pytest.mark.parametrize("name", ["generated:average", "generated:cartoon", "Mousey", "Warrok_W_Kurniawan"])
def test_semantic_consistency(name):
    ch = character(name)
    s = extract_sensors(ch, "paper")
    o, d, _ = sensor_rays(ch, "paper")
    fwd = ch.forward.double()
    front = _index(s, BONE_INDEX["LeftForeArm"], 0.5, 0.0)
    back = _index(s, BONE_INDEX["Spine"], 0.5, math.pi)
    for i, sign in ((front, 1), (back, -1)):
        assert s.valid[i], f"{name}: sensor {i} ({s.coords[i].tolist()}) is invalid"
        assert sign * float(s.frames[i, 0].double() @ fwd) > 0  # (Mousey's lower back shelf tilts it up: 0.45)
        assert sign * float((s.points[i].double() - o[i]) @ fwd) > 0
    top = _index(s, BONE_INDEX["LeftArm"], 0.5, 0.5 * math.pi)  # d_forward × d_bone = +Y on the left arm
    assert s.valid[top] and float(s.frames[top, 0, 1]) > 0.5
    shin = _index(s, BONE_INDEX["RightLeg"], 0.5, 0.0)
    assert s.valid[shin] and float(s.frames[shin, 0].double() @ fwd) > 0  # (Mousey: under a trouser cuff, 0.43)
