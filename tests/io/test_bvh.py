"""BVH reader and writer: synthetic files for the conventions and errors, the real clips of ../shared/data."""

from __future__ import annotations

import functools
import json
import os

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

import meshret
from meshret.errors import FileFormatError, MeshretError
from meshret.io.bvh import (
    BvhData, bvh_local_transforms, fps_from_frame_time, parse_bvh, read_bvh, read_bvh_motion, write_bvh,
    write_bvh_motion,
)
from meshret.io.rig import SourceRig, rig_fk
from meshret.kinematics import forward_kinematics
from meshret.skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS
from tests.conftest import SHARED_DATA, mixamo_clips, shared_path

TOL = 1e-3  # cm

# ------------------------------------------------------------------------------------------- helpers


def _other_bvhs() -> list[str]:
    found = sorted(str(p.relative_to(SHARED_DATA)) for p in SHARED_DATA.glob("bvh/*/*.bvh"))
    return found or ["bvh/<absent>"]


ALL_BVH = [f"mixamo/motions/{c}" for c in mixamo_clips()] + _other_bvhs()


@functools.lru_cache(maxsize=None)
def _load(rel: str):
    """Each real file is parsed once per test session (they are 0.3-4 MB)."""
    return meshret.load_motion(shared_path(*rel.split("/")))


@functools.lru_cache(maxsize=None)
def _read(rel: str):
    return read_bvh(shared_path(*rel.split("/")))


def _canonical_positions(motion, offsets=None) -> np.ndarray:
    offsets = motion.skeleton.offsets if offsets is None else offsets
    _, pos = forward_kinematics(motion.matrices().double(), motion.root.double(), offsets.double(),
                                CANONICAL_PARENTS)
    return pos.numpy()


def _write(tmp_path, text: str, name="clip.bvh"):
    p = tmp_path / name
    p.write_text(text)
    return p


TWO_JOINTS = """HIERARCHY
ROOT Root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Child
  {
    OFFSET 10 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.033333
1 2 3 90 0 0 0 0 0
0 0 0 0 0 0 30 40 50
"""


# ------------------------------------------------------------------------------------------- synthetic


def test_two_joint_known_angles(tmp_path):
    path = _write(tmp_path, TWO_JOINTS)
    rig, glob, fps, data = read_bvh(path)
    assert data.names == ["Root", "Child"] and data.parents == [-1, 0]
    assert data.channels[1] == ["Zrotation", "Xrotation", "Yrotation"]
    np.testing.assert_allclose(data.end_sites[1], [0, 5, 0])
    assert fps == 30.0 and glob.shape == (2, 2, 4, 4)
    # frame 0: root at (1, 2, 3) turned 90 deg about Z: the child's (10, 0, 0) offset points along +Y
    np.testing.assert_allclose(glob[0, 0, :3, 3], [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(glob[0, 1, :3, 3], [1, 12, 3], atol=1e-12)
    # rest pose: identity rotations at the cumulative offsets
    np.testing.assert_allclose(rig.rest_global[:, :3, 3], [[0, 0, 0], [10, 0, 0]])
    np.testing.assert_allclose(rig.rest_global[:, :3, :3], np.tile(np.eye(3), (2, 1, 1)))


def test_rotation_order_is_intrinsic_in_written_order(tmp_path):
    data = parse_bvh(_write(tmp_path, TWO_JOINTS))
    local = bvh_local_transforms(data)

    def axis(a, deg):
        return Rotation.from_euler(a, deg, degrees=True).as_matrix()

    expected = axis("z", 30) @ axis("x", 40) @ axis("y", 50)  # "Zrotation Xrotation Yrotation"
    np.testing.assert_allclose(local[1, 1, :3, :3], expected, atol=1e-12)
    np.testing.assert_allclose(local[1, 1, :3, 3], [10, 0, 0])  # no position channels: the OFFSET
    np.testing.assert_allclose(local[0, 0, :3, :3], axis("z", 90), atol=1e-12)


def test_six_channels_everywhere_and_any_frame_time(tmp_path):
    text = """HIERARCHY
ROOT A
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
\tJOINT B
\t{
\t\tOFFSET 0 1 0
\t\tCHANNELS 6 Zposition Yposition Xposition Xrotation Zrotation Yrotation
\t\tEnd Site { OFFSET 0 1 0 }
\t}
}
MOTION
Frames:\t1
Frame Time:\t0.0123
0 0 0 0 0 0 7 8 9 0 0 0
"""
    rig, glob, fps, data = read_bvh(_write(tmp_path, text))
    np.testing.assert_allclose(glob[0, 1, :3, 3], [9, 8, 7])  # position channels replace the OFFSET
    assert fps == pytest.approx(1 / 0.0123)
    assert fps_from_frame_time(0.016667) == 60.0 and fps_from_frame_time(0.0083333) == 120.0


def test_meta_is_json_safe_and_rig_round_trips(tmp_path):
    rig, *_ = read_bvh(_write(tmp_path, TWO_JOINTS))
    again = SourceRig.from_dict(json.loads(json.dumps(rig.to_dict())))
    assert again.meta["format"] == "bvh" and again.meta["channels"] == rig.meta["channels"]
    assert again.meta["end_sites"] == {"1": [0.0, 5.0, 0.0]}


def test_raw_write_read_synthetic(tmp_path):
    rig, glob, fps, data = read_bvh(_write(tmp_path, TWO_JOINTS))
    out = tmp_path / "out.bvh"
    write_bvh(out, rig, bvh_local_transforms(data), fps)
    rig2, glob2, fps2, data2 = read_bvh(out)
    assert data2.channels == data.channels and data2.names == data.names and fps2 == fps
    np.testing.assert_allclose(data2.end_sites[1], [0, 5, 0])
    np.testing.assert_allclose(glob2, glob, atol=1e-5)


def _random_rig_with_rest_rotations(seed=0):
    """A glTF-like chain with rest rotations and a branch, and random poses of it."""
    rng = np.random.default_rng(seed)
    names, parents = ["root", "a", "b", "c", "d"], [-1, 0, 1, 2, 1]
    J, T = len(names), 7
    rest_local = np.tile(np.eye(4), (J, 1, 1))
    rest_local[:, :3, :3] = Rotation.random(J, random_state=seed).as_matrix()
    rest_local[:, :3, 3] = rng.normal(size=(J, 3)) * 10
    rig = SourceRig(names, parents, rig_fk(SourceRig(names, parents, np.tile(np.eye(4), (J, 1, 1))),
                                           rest_local[None])[0], {"format": "gltf"})
    local = np.broadcast_to(rest_local, (T, J, 4, 4)).copy()
    local[:, :, :3, :3] = Rotation.random(T * J, random_state=seed + 1).as_matrix().reshape(T, J, 3, 3)
    local[:, 0, :3, 3] = rng.normal(size=(T, 3)) * 50
    return rig, local


def test_write_rig_from_another_format(tmp_path):
    rig, local = _random_rig_with_rest_rotations()
    out = tmp_path / "gltf_rig.bvh"
    write_bvh(out, rig, local, 24.0)
    rig2, glob2, fps2, data2 = read_bvh(out)
    assert data2.names == rig.names and data2.parents == rig.parents and fps2 == 24.0
    assert data2.channels[0] == ["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"]
    assert all(c == ["Zrotation", "Yrotation", "Xrotation"] for c in data2.channels[1:])
    assert sorted(data2.end_sites) == [3, 4]  # the leaves
    # the BVH rest (all angles zero) is the rig's rest pose, world aligned
    np.testing.assert_allclose(rig2.rest_global[:, :3, 3], rig.rest_global[:, :3, 3], atol=1e-5)
    np.testing.assert_allclose(glob2[..., :3, 3], rig_fk(rig, local)[..., :3, 3], atol=1e-4)


# ------------------------------------------------------------------------------------------- errors


def _raises(path, *needles):
    with pytest.raises(MeshretError) as info:
        parse_bvh(path)
    assert isinstance(info.value, FileFormatError)
    msg = str(info.value)
    assert str(path) in msg
    for n in needles:
        assert n in msg, msg
    return msg


def test_truncated_mid_frame(tmp_path):
    text = TWO_JOINTS.rstrip()
    path = _write(tmp_path, text[: text.rfind(" 40 ")])
    _raises(path, "truncated", "frame 1", "line 20")


def test_truncated_missing_frames_and_sections(tmp_path):
    lines = TWO_JOINTS.splitlines()
    _raises(_write(tmp_path, "\n".join(lines[:-1]), "a.bvh"), "truncated", "1 of the 2 frames")
    _raises(_write(tmp_path, "\n".join(lines[:15]), "b.bvh"), "MOTION")
    _raises(_write(tmp_path, "\n".join(lines[:16]), "c.bvh"), "Frames")
    _raises(_write(tmp_path, "\n".join(lines[:17]), "d.bvh"), "Frame Time")
    _raises(_write(tmp_path, "\n".join(lines[:13] + lines[15:]), "e.bvh"), "still open", "'Root'")
    _raises(_write(tmp_path, "\n".join(lines[:15] + ["}"] + lines[15:]), "f.bvh"), "line 16", "unbalanced")


def test_channel_count_mismatch(tmp_path):
    text = TWO_JOINTS.replace("0 0 0 0 0 0 30 40 50", "0 0 0 0 0 0 30 40\n0 0 0 0 0 0 0 0 0")
    text = text.replace("Frames: 2", "Frames: 3")
    _raises(_write(tmp_path, text), "line 20", "frame 1 has 8 values, the hierarchy declares 9 channels")


def test_nan_rotation(tmp_path):
    path = _write(tmp_path, TWO_JOINTS.replace("30 40 50", "30 nan 50"))
    _raises(path, "NaN rotation in frame 1, joint 'Child'", "Xrotation")


def test_garbage_token(tmp_path):
    _raises(_write(tmp_path, TWO_JOINTS.replace("30 40 50", "30 4O 50"), "a.bvh"), "line 20", "'4O' is not a number")
    _raises(_write(tmp_path, TWO_JOINTS.replace("OFFSET 10 0 0", "OFFSET 10 x 0"), "b.bvh"), "line 8", "OFFSET")


def test_unknown_channel(tmp_path):
    path = _write(tmp_path, TWO_JOINTS.replace("Zrotation Xrotation Yrotation", "Zrotation Wrotation Yrotation"))
    _raises(path, "line 9", "unknown channel 'Wrotation'", "'Child'")


def test_write_into_missing_folder_creates_nothing(tmp_path):
    rig, glob, fps, data = read_bvh(_write(tmp_path, TWO_JOINTS))
    target = tmp_path / "nope" / "out.bvh"
    with pytest.raises(FileFormatError, match="nope"):
        write_bvh(target, rig, bvh_local_transforms(data), fps)
    assert not (tmp_path / "nope").exists()


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    rig, glob, fps, data = read_bvh(_write(tmp_path, TWO_JOINTS, "src.bvh"))
    out_dir = tmp_path / "out"
    out_dir.mkdir()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        write_bvh(out_dir / "x.bvh", rig, bvh_local_transforms(data), fps)
    assert list(out_dir.iterdir()) == []


# ------------------------------------------------------------------------------------------- real data


@pytest.mark.parametrize("rel", ALL_BVH)
def test_real_file_loads_onto_canonical_skeleton(rel):
    m = _load(rel)
    assert m.joint_names == list(CANONICAL_JOINTS) and m.rotations.shape[1:] == (22, 6)
    assert m.skeleton.names == list(CANONICAL_JOINTS)
    assert m.joint_map.scheme in {"mixamo", "cmu", "bandai"}
    assert torch.isfinite(m.rotations).all() and torch.isfinite(m.root).all()
    if rel.startswith("mixamo/"):
        assert m.fps == 60.0 and m.num_frames >= 270
    # the canonical joints sit exactly where the rig's own joints do, for rigs whose folded joints do not
    # move off their parent (Mixamo, Bandai); test_cmu_folded_neck_is_not_exact shows the CMU limitation
    if not rel.startswith("bvh/cmu"):
        rig, glob, _, _ = _read(rel)
        pos = _canonical_positions(m)
        for c, s in enumerate(m.joint_map.source):
            if s is not None:
                np.testing.assert_allclose(pos[:, c], glob[:, s, :3, 3], atol=TOL, err_msg=CANONICAL_JOINTS[c])


# The data README says "the BVH offsets of a clip match its performer's npz skeleton". Measured, that holds
# for 7 of the 8 Mousey clips (to 1e-6 cm) only. The others are real data differences, not reader errors:
#  * Mousey/Angry: same bone lengths (to 7e-5 cm) but another rest pose (forearm/hand offsets straight along
#    X in the BVH, bent in the npz): up to 0.96 cm.
#  * Sporty_Granny clips with the extra `Pelvis` joint (88 joints, no prefix): the Pelvis has a zero offset,
#    so folding changes nothing; bone lengths agree to 6e-5 cm, but the rest pose differs (arms straight,
#    hips at x=0, z=0 instead of (-0.15, 2.22)): up to 2.53 cm.
#  * Sporty_Granny clips with the `mixamorig:` 99-joint rig: a different skeleton (bone lengths differ by up
#    to 1.79 cm, e.g. toes 19.0 vs 17.2 cm).
OFFSET_MISMATCH = {
    "Mousey/Angry.bvh": "another rest pose than the npz (same bone lengths)",
    **{f"Sporty_Granny/{c}.bvh": "Pelvis rig: another rest pose than the npz (same bone lengths)"
       for c in ("Hip Hop Dancing", "Hip Hop Dancing2", "House Dancing", "Robot Hip Hop Dance")},
    **{f"Sporty_Granny/{c}.bvh": "mixamorig: rig: another skeleton than the npz (bone lengths differ)"
       for c in ("Angry", "Gangnam Style", "Salsa Dancing", "Swing Dancing", "Wave Hip Hop Dance")},
}


def _offset_params():
    return [pytest.param(c, marks=pytest.mark.xfail(strict=True, reason=OFFSET_MISMATCH[c]))
            if c in OFFSET_MISMATCH else c for c in mixamo_clips()]


def _npz_skeleton(clip):
    return np.load(shared_path("mixamo", "characters", clip.split("/")[0] + ".npz"))["skeleton"].astype(np.float64)


@pytest.mark.parametrize("clip", _offset_params())
def test_mixamo_offsets_match_character(clip):
    m = _load(f"mixamo/motions/{clip}")
    skel = _npz_skeleton(clip)
    off = m.skeleton.offsets.double().numpy()
    np.testing.assert_allclose(off[1:], skel[1:], atol=TOL, rtol=0)
    hips_offset = np.asarray(m.rig.meta["offsets"][m.joint_map.source[0]])
    np.testing.assert_allclose(hips_offset, skel[0], atol=TOL, rtol=0)


@pytest.mark.parametrize("clip", [c for c in mixamo_clips() if "same bone lengths" in OFFSET_MISMATCH.get(c, "")])
def test_mixamo_rest_pose_mismatch_keeps_bone_lengths(clip):
    """Where the offsets differ only by rest pose, the bone lengths still agree: the reader reads them right."""
    m = _load(f"mixamo/motions/{clip}")
    off = m.skeleton.offsets.double().numpy()
    np.testing.assert_allclose(np.linalg.norm(off[1:], axis=1), np.linalg.norm(_npz_skeleton(clip)[1:], axis=1),
                               atol=TOL, rtol=0)


ROUND_TRIP = ["mixamo/motions/Mousey/Salsa Dancing.bvh", "mixamo/motions/Sporty_Granny/Hip Hop Dancing.bvh",
              "bvh/cmu/dme_example.bvh", "bvh/bandai/dataset-2_raise-up-both-hands_active_001.bvh"]


@pytest.mark.parametrize("rel", ROUND_TRIP)
def test_canonical_round_trip(rel, tmp_path):
    m = _load(rel)
    out = tmp_path / "rt.bvh"
    write_bvh_motion(out, m, m.skeleton.offsets.double().numpy(), m.rig, m.joint_map)
    m2 = read_bvh_motion(out)
    assert m2.num_frames == m.num_frames and m2.fps == m.fps and m2.rig.names == m.rig.names
    np.testing.assert_allclose(m2.skeleton.offsets.numpy(), m.skeleton.offsets.numpy(), atol=TOL)
    err = np.abs(_canonical_positions(m2) - _canonical_positions(m)).max()
    assert err < TOL, f"canonical joints moved by up to {err:.2e} cm"


@pytest.mark.parametrize("rel", ROUND_TRIP)
def test_raw_round_trip_all_joints(rel, tmp_path):
    rig, glob, fps, data = _read(rel)
    out = tmp_path / "raw.bvh"
    write_bvh(out, rig, bvh_local_transforms(data), fps)
    rig2, glob2, fps2, data2 = read_bvh(out)
    assert data2.names == data.names and data2.channels == data.channels and fps2 == fps
    assert sorted(data2.end_sites) == sorted(data.end_sites)
    err = np.abs(glob2[..., :3, 3] - glob[..., :3, 3]).max()
    assert err < TOL, f"joints moved by up to {err:.2e}"


def test_cmu_folded_neck_is_not_exact():
    """Documents a limitation of the canonical conversion, not of the reader: CMU's Neck1 sits between the
    mapped Neck and Head with its own rotation and a 1.6-unit offset; folding it into Neck keeps the Head's
    rotation but not its position (the canonical skeleton has fixed offsets)."""
    rel = "bvh/cmu/dme_example.bvh"
    m = _load(rel)
    rig, glob, _, _ = _read(rel)
    pos = _canonical_positions(m)
    errs = {CANONICAL_JOINTS[c]: np.abs(pos[:, c] - glob[:, s, :3, 3]).max() for c, s in enumerate(m.joint_map.source)}
    assert errs["Head"] > 0.1
    assert max(v for k, v in errs.items() if k != "Head") < TOL


def test_bvh_data_is_a_dataclass(tmp_path):
    data = parse_bvh(_write(tmp_path, TWO_JOINTS))
    assert isinstance(data, BvhData) and data.frames.shape == (2, 9) and data.frames.dtype == np.float64
    assert data.offsets.shape == (2, 3) and data.frame_time == pytest.approx(0.033333)


def test_writer_warns_when_channels_cannot_hold_the_motion(tmp_path):
    """Offsets other than the rig's own move joints that only have rotation channels: the writer says so."""
    m = _load("mixamo/motions/Mousey/Salsa Dancing.bvh")
    short = m.slice(0, 5)
    with pytest.warns(UserWarning, match="cannot hold their whole motion"):
        write_bvh_motion(tmp_path / "w.bvh", short, m.skeleton.offsets.numpy() * 1.1, m.rig, m.joint_map)
    assert read_bvh_motion(tmp_path / "w.bvh").num_frames == 5


def test_npz_rig_round_trip_keeps_joint_positions(tmp_path):
    """A rig stored in an order other than depth-first (the npz/canonical order) is written correctly."""

    import meshret
    from meshret.io.bvh import write_bvh_motion
    from meshret.kinematics import forward_kinematics
    from meshret.skeleton import CANONICAL_PARENTS

    ch = meshret.load_character(shared_path("mixamo", "characters", "Mousey.npz"))
    m = meshret.load_motion(shared_path("mixamo", "motions", "Mousey", "Angry.bvh")).slice(0, 40)
    out = tmp_path / "on_npz_rig.bvh"
    write_bvh_motion(out, m, ch.skeleton.offsets, ch.rig, ch.joint_map)
    back = meshret.load_motion(out)
    _, p0 = forward_kinematics(m.matrices(), m.root, ch.skeleton.offsets, CANONICAL_PARENTS)
    _, p1 = forward_kinematics(back.matrices(), back.root, back.skeleton.offsets, CANONICAL_PARENTS)
    assert float((p0 - p1).abs().max()) < 1e-3
