"""glTF/GLB reader and animated-GLB writer: real Mixamo files (skipped without ../shared/data) and synthetic ones."""

from __future__ import annotations

import warnings

import numpy as np
import pygltflib
import pytest
import torch

import meshret
from meshret.character import Character
from meshret.errors import FileFormatError, JointMappingError
from meshret.io.gltf import (
    _load, _sample_sampler, list_gltf_animations, read_accessor, read_gltf_character, read_gltf_motion, read_gltf_rig,
    read_gltf_skin, rigid_cm, sample_gltf_animation, slerp,
)
from meshret.io.gltf_write import write_gltf_animation
from meshret.io.rig import rig_facing
from meshret.kinematics import forward_kinematics, skin, skinning_transforms
from meshret.motion import Motion
from meshret.skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS, canonical_skeleton
from tests.conftest import shared_path

CHARACTERS = {"Soldier.glb": 7434, "Ely.glb": 5040, "Mannequin.glb": 15882}


def gltf_file(name):
    return shared_path("gltf", name)


@pytest.fixture(scope="module")
def soldier():
    path = gltf_file("Soldier.glb")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_gltf_character(path)


@pytest.fixture(scope="module")
def soldier_walk():
    return read_gltf_motion(gltf_file("Soldier.glb"), animation="Walk")


def _rest_lbs(character):
    skel = character.skeleton
    eye = torch.eye(3).expand(skel.num_joints, 3, 3)
    gr, gp = forward_kinematics(eye, skel.offsets[0], skel.offsets, skel.parents)
    return skin(character.vertices, character.weights, *skinning_transforms(gr, gp, skel.rest_positions))


def _canonical_skinning(character, motion):
    gr, gp = forward_kinematics(motion.matrices(), motion.root, character.skeleton.offsets, character.skeleton.parents)
    rot, tr = skinning_transforms(gr, gp, character.skeleton.rest_positions)
    return skin(character.vertices, character.weights, rot, tr).double().numpy()


# ---------------------------------------------------------------------------------------------- real characters


@pytest.mark.shared
@pytest.mark.parametrize("name", sorted(CHARACTERS))
def test_character_loads_and_maps(name):
    path = gltf_file(name)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ch = meshret.load_character(path)
    weight_warnings = [str(w.message) for w in caught if "weight sums" in str(w.message)]
    if name == "Soldier.glb":
        assert weight_warnings and "0.98" in weight_warnings[0] and "Soldier.glb" in weight_warnings[0]
    assert ch.num_vertices == CHARACTERS[name]
    assert ch.joint_map.scheme == "mixamo" and all(s is not None for s in ch.joint_map.source)
    assert ch.weights.shape == (ch.num_vertices, 22)
    torch.testing.assert_close(ch.weights.sum(1), torch.ones(ch.num_vertices), atol=1e-5, rtol=0)
    assert 150 < ch.height < 200  # centimetres
    assert ch.vertices[:, 1].min() > -2  # feet on the floor, Y up
    # LBS at the rest pose reproduces the rest mesh
    assert (_rest_lbs(ch) - ch.vertices).abs().max() < 1e-4


@pytest.mark.shared
def test_soldier_rig_merges_skins():
    rig, info = read_gltf_rig(gltf_file("Soldier.glb"))
    assert len(info["skins"]) == 2 and [s["joints"] for s in info["skins"]] == [49, 2]
    assert len(rig.names) == 49 and len(set(rig.meta["nodes"])) == 49  # visor joints are shared nodes
    assert all(p < j for j, p in enumerate(rig.parents))
    assert info["unit_scale"] == 100.0 and info["shared_joint_bind_mismatch_cm"] < 1e-3
    R = rig.rest_global[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-6)


@pytest.mark.shared
def test_blender_world_space_bind_detected():
    rig, info = read_gltf_rig(gltf_file("Mannequin.glb"))
    assert info["skins"][0]["bind_space"] == "world"  # the Armature node's transform must be ignored
    hips = rig.names.index("mixamorig:Hips")
    assert 90 < rig.rest_global[hips, 1, 3] < 110


@pytest.mark.shared
def test_simple_skinning_unmappable_but_rig_reads():
    path = gltf_file("SimpleSkinning.gltf")
    rig, info = read_gltf_rig(path)
    assert rig.names == ["Armature_rootJoint", "leg.R_Armature", "leg.L_Armature"]
    assert rig.parents == [-1, 0, 0]
    with pytest.raises(JointMappingError, match="cannot map the skeleton") as err:
        meshret.load_character(path)
    assert "Hips" in str(err.value) and "SimpleSkinning.gltf" in str(err.value)
    assert read_gltf_skin(path).vertices.shape == (64, 3)


# ---------------------------------------------------------------------------------------------- animations


@pytest.mark.shared
def test_soldier_animations():
    path = gltf_file("Soldier.glb")
    anims = list_gltf_animations(path)
    assert [a[0] for a in anims] == ["Idle", "Run", "TPose", "Walk"]
    for name, duration, keys in anims:
        m = read_gltf_motion(path, animation=name)
        assert m.name == name and m.source == str(path) and m.fps == 30.0
        assert m.num_frames == int(np.floor(duration * 30 + 1e-6)) + 1
        assert m.rotations.shape == (m.num_frames, 22, 6)
        assert m.skeleton.num_joints == 22 and m.rig is not None and m.joint_map.scheme == "mixamo"
    with pytest.raises(FileFormatError, match="Walk"):
        read_gltf_motion(path, animation="Dance")
    assert meshret.load_motion(path, animation=3).name == "Walk"


@pytest.mark.shared
def test_soldier_walk_canonical_skinning_is_exact(soldier, soldier_walk):
    """Canonical LBS equals the file's own glTF skinning (joint matrix = world · IBM on the raw vertices)."""
    path = gltf_file("Soldier.glb")
    doc = _load(path)
    g = doc.gltf
    _, world = sample_gltf_animation(path, animation="Walk")
    unit = soldier.rig.meta["unit_scale"]
    posed, raw_w, raw_j = [], [], []
    for node in (n for n in doc.order if g.nodes[n].skin is not None):
        sk = g.skins[g.nodes[node].skin]
        ibm = read_accessor(doc, sk.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
        M = world[:, sk.joints] @ ibm  # the file's joint matrices
        rows = np.array([soldier.rig.meta["nodes"].index(j) for j in sk.joints])
        for prim in g.meshes[g.nodes[node].mesh].primitives:
            v = read_accessor(doc, prim.attributes.POSITION)
            J = read_accessor(doc, prim.attributes.JOINTS_0)
            W = read_accessor(doc, prim.attributes.WEIGHTS_0)
            W = W / W.sum(1, keepdims=True)
            vh = np.concatenate([v, np.ones((len(v), 1))], 1)
            p = np.einsum("tvkab,vb,vk->tva", M[:, J], vh, W, optimize=True)[..., :3] * unit
            posed.append(p)
            raw_j.append(rows[J])
            raw_w.append(W)
    posed = np.concatenate(posed, 1)
    # the canonical frame faces +Z, Soldier.glb faces -Z: the canonical skinning turned back to the file's frame
    to_file = rig_facing(soldier.rig, soldier.joint_map)
    assert np.allclose(to_file, np.diag([-1.0, 1.0, -1.0]))
    canon = _canonical_skinning(soldier, soldier_walk) @ to_file.T
    assert posed.shape == canon.shape
    # vertices bound only to canonical joints: exact
    mapped = set(soldier.joint_map.source)
    only_canonical = np.array([all(j in mapped for j, w in zip(jr, wr) if w > 0)
                               for jr, wr in zip(np.concatenate(raw_j), np.concatenate(raw_w))])
    assert only_canonical.sum() > 5000
    err = np.abs(posed - canon)[:, only_canonical].max()
    assert err < 1e-3, err
    # all vertices, with the fingers (not canonical) made to follow their hands rigidly
    nodes = soldier.rig.meta["nodes"]
    A = rigid_cm(world[:, nodes], unit) @ np.linalg.inv(soldier.rig.rest_global)
    jm = soldier.joint_map
    A_rigid = A[:, [jm.source[jm.fold[j]] for j in range(len(nodes))]]
    with pytest.warns(UserWarning, match="weight sums"):
        wr = read_gltf_skin(path).weights
    vh = np.concatenate([soldier.vertices.double().numpy() @ to_file.T, np.ones((soldier.num_vertices, 1))], 1)
    assert np.abs(np.einsum("tjab,vb,vj->tva", A_rigid, vh, wr, optimize=True)[..., :3] - canon).max() < 1e-3
    # and the rig (all joints, unfolded weights, cm) reproduces the file everywhere
    assert np.abs(np.einsum("tjab,vb,vj->tva", A, vh, wr, optimize=True)[..., :3] - posed).max() < 1e-3


# ---------------------------------------------------------------------------------------------- writer


@pytest.mark.shared
def test_round_trip_soldier_walk(tmp_path, soldier, soldier_walk):
    out = write_gltf_animation(tmp_path / "walk.glb", soldier, soldier_walk)
    ch = read_gltf_character(out)
    m = read_gltf_motion(out)
    assert ch.rig.names == soldier.rig.names and m.name == "Walk" and m.num_frames == soldier_walk.num_frames
    _, p0 = forward_kinematics(soldier_walk.matrices(), soldier_walk.root, soldier.skeleton.offsets,
                               soldier.skeleton.parents)
    _, p1 = forward_kinematics(m.matrices(), m.root, ch.skeleton.offsets, ch.skeleton.parents)
    assert (p0 - p1).abs().max() < 1e-3
    assert (ch.vertices - soldier.vertices).abs().max() < 1e-3
    # written in the file's own frame: it still faces -Z, as Soldier.glb does
    assert np.allclose(rig_facing(ch.rig, ch.joint_map), np.diag([-1.0, 1.0, -1.0]))
    g = pygltflib.GLTF2().load(str(out))
    assert len(g.animations) == 1
    T, fps = soldier_walk.num_frames, soldier_walk.fps
    durations = {g.accessors[s.input].max[0] - g.accessors[s.input].min[0] for s in g.animations[0].samplers}
    assert max(abs(d - (T - 1) / fps) for d in durations) < 1e-6
    assert list(tmp_path.iterdir()) == [out]  # no temporary file left


_SYNTHETIC_OFFSETS = {
    "Hips": (0, 95, 0), "Spine": (0, 10, 0), "Spine1": (0, 10, 0), "Spine2": (0, 10, 0), "Neck": (0, 12, 0),
    "Head": (0, 10, 0), "LeftUpLeg": (9, -5, 0), "LeftLeg": (0, -40, 0), "LeftFoot": (0, -45, -3),
    "LeftToeBase": (0, -3, 12), "LeftShoulder": (6, 8, 0), "LeftArm": (12, 0, 0), "LeftForeArm": (25, 0, 0),
    "LeftHand": (25, 0, 0),
}


def _synthetic_character(seed=0):
    """A small canonical character without a rig: points around each joint, bound to it and its parent."""
    rng = np.random.default_rng(seed)
    offsets = np.array([_SYNTHETIC_OFFSETS.get(n, (0, 0, 0)) for n in CANONICAL_JOINTS], dtype=np.float64)
    for c, n in enumerate(CANONICAL_JOINTS):
        if n.startswith("Right"):
            offsets[c] = np.array(_SYNTHETIC_OFFSETS["Left" + n[5:]]) * (-1, 1, 1)
    skel = canonical_skeleton(torch.tensor(offsets, dtype=torch.float32))
    pos = skel.rest_positions.double().numpy()
    V = np.repeat(pos, 6, axis=0) + rng.normal(scale=2.0, size=(22 * 6, 3))
    W = np.zeros((22 * 6, 22))
    for c in range(22):
        W[6 * c:6 * c + 6, c] += 0.7
        W[6 * c:6 * c + 6, max(CANONICAL_PARENTS[c], 0)] += 0.3
    F = np.arange(len(V) // 3 * 3).reshape(-1, 3)
    return Character("synthetic", V, F, skel, W)


def _random_motion(T=9, seed=1):
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    R = Rotation.from_rotvec(rng.normal(scale=0.4, size=(T * 22, 3))).as_matrix().reshape(T, 22, 3, 3)
    root = np.array([0, 95, 0]) + rng.normal(scale=5, size=(T, 3))
    return Motion(root, R, fps=24.0, name="random")


def test_round_trip_canonical_synthetic(tmp_path):
    """Without real data: a canonical character (no rig) writes a 22-joint skin that reads back exactly."""
    ch, motion = _synthetic_character(), _random_motion()
    out = write_gltf_animation(tmp_path / "syn.glb", ch, motion)
    back = read_gltf_character(out)
    m = read_gltf_motion(out, fps=24.0)
    assert back.rig.names[0] == "Hips" and len(back.rig.names) == 22
    assert (back.vertices - ch.vertices).abs().max() < 1e-3
    assert (back.weights - ch.weights).abs().max() < 1e-5  # two weights per vertex survive the top-4
    _, p0 = forward_kinematics(motion.matrices(), motion.root, ch.skeleton.offsets, ch.skeleton.parents)
    _, p1 = forward_kinematics(m.matrices(), m.root, back.skeleton.offsets, back.skeleton.parents)
    assert m.num_frames == motion.num_frames and (p0 - p1).abs().max() < 1e-3
    assert np.abs(_canonical_skinning(back, m) - _canonical_skinning(ch, motion)).max() < 1e-3
    g = pygltflib.GLTF2().load(str(out))
    assert g.accessors[g.animations[0].samplers[0].input].max[0] == pytest.approx(8 / 24.0)
    # metres in the file, person sized
    hips = g.nodes[g.skins[0].joints[0]]
    assert 0.5 < hips.translation[1] < 1.5


def test_write_into_missing_folder_leaves_nothing(tmp_path):
    ch, motion = _synthetic_character(), _random_motion(T=3)
    missing = tmp_path / "nope"
    with pytest.raises(FileFormatError, match="nope"):
        write_gltf_animation(missing / "a.glb", ch, motion)
    assert not missing.exists() and list(tmp_path.iterdir()) == []


def test_glb_without_skin(tmp_path):
    import trimesh

    path = tmp_path / "box.glb"
    trimesh.creation.box().export(path)
    with pytest.raises(FileFormatError, match="no skinned mesh") as err:
        meshret.load_character(path)
    assert "box.glb" in str(err.value)
    with pytest.raises(FileFormatError, match="box.glb"):
        read_gltf_motion(path)


def test_sampler_interpolation():
    """LINEAR slerps rotations, STEP holds, CUBICSPLINE is the Hermite spline of its value/tangent triplets."""

    class Doc:
        path = "mem.glb"
        data = {}

        def accessor(self, i):
            return self.data[i]

    class Smp:
        def __init__(self, interp):
            self.input, self.output, self.interpolation = 0, 1, interp

    doc = Doc()
    q0, q1 = np.array([0, 0, 0, 1.0]), np.array([0, np.sin(np.pi / 4), 0, np.cos(np.pi / 4)])  # 0 and 90° about Y
    doc.data = {0: np.array([[0.0], [1.0]]), 1: np.stack([q0, -q1])}  # -q1: shortest path must be taken
    t = np.array([-1.0, 0.0, 0.5, 1.0, 2.0])
    q = _sample_sampler(doc, Smp("LINEAR"), t, "rotation", "test")
    half = np.array([0, np.sin(np.pi / 8), 0, np.cos(np.pi / 8)])
    np.testing.assert_allclose(np.abs(q @ half)[2], 1.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(q @ q0)[:2], 1.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(q @ q1)[3:], 1.0, atol=1e-12)
    np.testing.assert_allclose(slerp(q0, q1, 0.5), half, atol=1e-12)
    doc.data = {0: np.array([[0.0], [1.0], [3.0]]), 1: np.array([[0.0, 0, 0], [1, 1, 1], [5, 5, 5]])}
    v = _sample_sampler(doc, Smp("STEP"), np.array([0.0, 0.99, 1.0, 2.9, 3.0, 4.0]), "translation", "test")
    np.testing.assert_allclose(v[:, 0], [0, 0, 1, 1, 5, 5])
    # cubic: value 0 -> 1 over 2 s with zero tangents is smoothstep; with tangent 1 at both ends: linear slope
    doc.data = {0: np.array([[0.0], [2.0]]), 1: np.repeat([[0.0], [0.0], [0.0], [0.0], [1.0], [0.0]], 3, axis=1)}
    v = _sample_sampler(doc, Smp("CUBICSPLINE"), np.array([0.0, 1.0, 2.0, 0.5]), "translation", "test")
    np.testing.assert_allclose(v[:, 0], [0, 0.5, 1, 3 * 0.25**2 - 2 * 0.25**3])
    doc.data[1] = np.repeat([[0.5], [0.0], [0.5], [0.5], [1.0], [0.5]], 3, axis=1)
    v = _sample_sampler(doc, Smp("CUBICSPLINE"), np.array([0.5, 1.5]), "translation", "test")
    np.testing.assert_allclose(v[:, 0], [0.25, 0.75])


@pytest.mark.parametrize("extent, unit", [(1.8, 100.0), (180.0, 1.0), (0.6, 100.0), (25.0, 10.0), (10.8, 10.0),
                                          (1800.0, 0.1), (0.018, 1e4)])
def test_unit_for_extent_keeps_the_rule_for_people_and_moves_it_by_decades(extent, unit):
    """The glTF rule (m, or cm past 20 units) when it reads a person; else the decade nearest 170 cm, noted."""
    from meshret.io.gltf.rig import unit_for_extent

    got, note = unit_for_extent(extent)
    assert got == pytest.approx(unit)
    assert (note is None) == (50 <= extent * (1.0 if extent > 20 else 100.0) <= 800)
    if note:
        assert f"x{unit:g}" in note and "cm" in note


@pytest.mark.parametrize("file_scale", [10.0, 0.1])
def test_a_figure_in_the_wrong_unit_reads_person_sized_with_a_warning(tmp_path, file_scale):
    """The same figure under a root node scaled 10x (or 0.1x) reads back the same size, with a warning."""
    ch, motion = _synthetic_character(), _random_motion(T=3)
    out = write_gltf_animation(tmp_path / "syn.glb", ch, motion)
    g = pygltflib.GLTF2().load(str(out))
    roots = list(g.scenes[0].nodes)
    g.nodes.append(pygltflib.Node(name="wrong_unit", scale=[file_scale] * 3, children=roots))
    g.scenes[0].nodes = [len(g.nodes) - 1]
    scaled = tmp_path / "scaled.glb"
    g.save(str(scaled))
    with pytest.warns(UserWarning, match=r"scaled\.glb: the figure is .* units across.*outside 50-800 cm"):
        back = read_gltf_character(scaled)
    assert (back.vertices - ch.vertices).abs().max() < 1e-3
    with pytest.warns(UserWarning, match="outside 50-800 cm"):
        m = read_gltf_motion(scaled, fps=24.0)
    assert (m.root - torch.as_tensor(motion.root, dtype=m.root.dtype)).abs().max() < 1e-3
