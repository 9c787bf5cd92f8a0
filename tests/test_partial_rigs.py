"""Rigs of other naming schemes and partial rigs: mapped (missing joints synthesised, extra ones folded),
retargeted onto a Mixamo character and written back onto their own rig.

The generated rigs are small BVH files written here (DAZ/Poser names) from a Mixamo-like rest pose, with
smooth random rotations on every joint; the written-back file must keep the input's joints, names and
frames, and (Copy keeps local rotations) the input's rotation channels on every joint that is not folded.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

import meshret
from meshret.errors import JointMappingError
from meshret.io.bvh import parse_bvh, write_bvh_motion
from meshret.joint_map import JointMapWarning, TOE_FRACTION, map_joints, synthesise_rest_positions
from meshret.retarget import Retargeter
from meshret.rotations import matrix_to_6d
from meshret.skeleton import CANONICAL_JOINTS, JOINT_INDEX
from tests.conftest import shared_path

#: A DAZ-style rig: (name, parent, offset cm); a person of ~175 cm facing +Z, Y up.
DAZ_FULL = [
    ("hip", None, (0, 95, 0)),
    ("abdomen", "hip", (0, 8, 0)), ("abdomen2", "abdomen", (0, 10, 0)), ("chest", "abdomen2", (0, 12, 0)),
    ("neck", "chest", (0, 18, 0)), ("head", "neck", (0, 10, 0)),
    ("lCollar", "chest", (4, 14, 0)), ("lShldr", "lCollar", (12, 0, 0)), ("lForeArm", "lShldr", (28, 0, 0)),
    ("lHand", "lForeArm", (25, 0, 0)),
    ("rCollar", "chest", (-4, 14, 0)), ("rShldr", "rCollar", (-12, 0, 0)), ("rForeArm", "rShldr", (-28, 0, 0)),
    ("rHand", "rForeArm", (-25, 0, 0)),
    ("lThigh", "hip", (9, -5, 0)), ("lShin", "lThigh", (0, -42, 0)), ("lFoot", "lShin", (0, -40, 0)),
    ("lToe", "lFoot", (0, -6, 13)),
    ("rThigh", "hip", (-9, -5, 0)), ("rShin", "rThigh", (0, -42, 0)), ("rFoot", "rShin", (0, -40, 0)),
    ("rToe", "rFoot", (0, -6, 13)),
]


def _drop(rig, *names):
    """Remove joints, re-parenting their children onto their parent (offsets added)."""
    rig = [list(j) for j in rig]
    for n in names:
        k = next(i for i, j in enumerate(rig) if j[0] == n)
        _, parent, off = rig.pop(k)
        for j in rig:
            if j[1] == n:
                j[1] = parent
                j[2] = tuple(np.add(j[2], off))
    return [tuple(j) for j in rig]


def _insert(rig, name, between, child, frac=0.5):
    """Insert a joint ``name`` on the bone ``between`` -> ``child`` at ``frac`` of its length."""
    out = []
    for j in rig:
        if j[0] == child:
            off = np.asarray(j[2], float)
            out.append((name, between, tuple(frac * off)))
            out.append((child, name, tuple((1 - frac) * off)))
        else:
            out.append(j)
    return out


PARTIAL = {
    "no_toes": _drop(DAZ_FULL, "lToe", "rToe"),
    "two_spine": _drop(DAZ_FULL, "abdomen2"),
    "no_neck": _drop(DAZ_FULL, "neck"),
    "no_collars_no_toes_one_spine": _drop(DAZ_FULL, "lCollar", "rCollar", "lToe", "rToe", "abdomen2", "chest"),
    "twist_bones": _insert(_insert(_insert(DAZ_FULL, "lShldrTwist", "lShldr", "lForeArm"), "rForeArmTwist", "rForeArm",
                                   "rHand"), "pelvis", "hip", "lThigh", frac=0.3),
}
SYNTHESISED = {
    "no_toes": ["LeftToeBase", "RightToeBase"],
    "two_spine": ["Spine1"],
    "no_neck": ["Neck"],
    "no_collars_no_toes_one_spine": ["Spine1", "Spine2", "LeftToeBase", "RightToeBase", "LeftShoulder",
                                     "RightShoulder"],
    "twist_bones": [],
}


def write_rig_bvh(path, rig, frames=20, fps=30, seed=0, moving=True):
    """A BVH of ``rig`` with smooth random rotations (ZXY, degrees) on every joint and a moving root."""
    rng = np.random.default_rng(seed)
    names = [j[0] for j in rig]
    kids = {n: [j[0] for j in rig if j[1] == n] for n in names}
    lines = ["HIERARCHY"]

    def emit(n, depth):
        pad = "  " * depth
        off = dict((j[0], j[2]) for j in rig)[n]
        kind = "ROOT" if depth == 0 else "JOINT"
        lines.append(f"{pad}{kind} {n}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {off[0]:.4f} {off[1]:.4f} {off[2]:.4f}")
        ch = "6 Xposition Yposition Zposition Zrotation Xrotation Yrotation" if depth == 0 else \
            "3 Zrotation Xrotation Yrotation"
        lines.append(f"{pad}  CHANNELS {ch}")
        for k in kids[n]:
            emit(k, depth + 1)
        if not kids[n]:
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET 0 5 0", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    emit(names[0], 0)
    t = np.linspace(0, 1, frames)[:, None]
    amp = rng.uniform(-25, 25, (1, 3 * len(rig))) if moving else np.zeros((1, 3 * len(rig)))
    phase = rng.uniform(0, 6.28, (1, 3 * len(rig)))
    rot = amp * np.sin(2 * np.pi * t + phase)
    root = np.asarray(rig[0][2], float) + np.hstack([30 * t, 2 * np.sin(6 * t), 10 * t])
    order = []

    def dfs(n):
        order.append(names.index(n))
        for k in kids[n]:
            dfs(k)

    dfs(names[0])
    cols = [root] + [rot[:, 3 * j:3 * j + 3] for j in order]
    data = np.hstack(cols)
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {1 / fps:.6f}"]
    lines += [" ".join(f"{v:.5f}" for v in row) for row in data]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def mixamo_pair():
    src = meshret.load_character(shared_path("mixamo", "characters", "Sporty_Granny.npz"))
    tgt = meshret.load_character(shared_path("mixamo", "characters", "Mousey.npz"))
    return src, tgt


def _roundtrip(path, src, tgt, tmp_path, mapping=None):
    """Read, retarget with Copy onto ``tgt``, write back onto the clip's own rig; (motion, out, written)."""
    motion = meshret.load_motion(path, mapping=mapping)
    out = Retargeter.copy().retarget(motion, src, tgt)
    back = tmp_path / f"{path.stem}_back.bvh"
    write_bvh_motion(back, out, motion.skeleton.offsets, motion.rig, motion.joint_map)
    return motion, out, back


def _assert_same_rig(a, b):
    da, db = parse_bvh(a), parse_bvh(b)
    assert db.names == da.names and db.parents == da.parents
    assert db.num_frames == da.num_frames
    return da, db


IDENTITY_6D = matrix_to_6d(torch.eye(3))


@pytest.mark.parametrize("variant", sorted(PARTIAL))
def test_partial_rig_synthesised_and_written_back(variant, mixamo_pair, tmp_path):
    src, tgt = mixamo_pair
    path = write_rig_bvh(tmp_path / f"{variant}.bvh", PARTIAL[variant])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        motion, out, back = _roundtrip(path, src, tgt, tmp_path)
    mapped_warnings = [w for w in caught if issubclass(w.category, JointMapWarning)]
    assert sorted(motion.joint_map.synthesised) == sorted(SYNTHESISED[variant])
    if SYNTHESISED[variant]:
        assert len(mapped_warnings) == 1  # one line listing them all
        msg = str(mapped_warnings[0].message)
        assert "\n" not in msg and all(j in msg for j in SYNTHESISED[variant])
    else:
        assert not mapped_warnings
    for j in SYNTHESISED[variant]:  # identity local rotation in the clip read and in the retargeted clip
        k = JOINT_INDEX[j]
        assert torch.allclose(motion.rotations[:, k], IDENTITY_6D.expand_as(motion.rotations[:, k]), atol=1e-5)
        assert torch.allclose(out.rotations[:, k], IDENTITY_6D.expand_as(out.rotations[:, k]), atol=1e-5)
    din, dout = _assert_same_rig(path, back)
    folded = set(motion.joint_map.folded)
    # Copy keeps local rotations: every joint that is mapped (and not below a folded, moving joint) has the
    # input's rotation channels back
    starts_in, starts_out = din.channel_starts, dout.channel_starts
    for j, n in enumerate(din.names):
        chain, p = set(), din.parents[j]
        while p >= 0:
            chain.add(din.names[p])
            p = din.parents[p]
        if n in folded or chain & folded or j == 0:
            continue
        a = din.frames[:, starts_in[j]:starts_in[j] + 3]
        b = dout.frames[:, starts_out[j] + len(dout.channels[j]) - 3:starts_out[j] + len(dout.channels[j])]
        np.testing.assert_allclose(b, a, atol=2e-2, err_msg=f"{variant}: joint {n}")
    for n in folded:  # folded joints stay at rest
        j = din.names.index(n)
        np.testing.assert_allclose(dout.frames[:, starts_out[j]:starts_out[j] + len(dout.channels[j])], 0, atol=1e-6)


def test_twist_bones_and_pelvis_fold():
    rig = PARTIAL["twist_bones"]
    names = [j[0] for j in rig]
    parents = [names.index(j[1]) if j[1] else -1 for j in rig]
    jm = map_joints(names, parents, warn=False)
    assert jm.folded == {"lShldrTwist": "LeftArm", "rForeArmTwist": "RightForeArm", "pelvis": "Hips"}
    assert dict(jm.describe())["LeftForeArm"] == "lForeArm"


def test_synthesised_rest_positions_follow_the_rules():
    pos = np.zeros((22, 3))
    pos[JOINT_INDEX["Hips"]] = (0, 100, 0)
    pos[JOINT_INDEX["Spine"]] = (0, 110, 0)
    pos[JOINT_INDEX["Head"]] = (0, 170, 0)
    for s, x in (("Left", 1), ("Right", -1)):
        pos[JOINT_INDEX[f"{s}Arm"]] = (x * 20, 150, 0)
        pos[JOINT_INDEX[f"{s}ForeArm"]] = (x * 45, 150, 0)
        pos[JOINT_INDEX[f"{s}Hand"]] = (x * 70, 150, 0)
        pos[JOINT_INDEX[f"{s}UpLeg"]] = (x * 9, 95, 0)
        pos[JOINT_INDEX[f"{s}Leg"]] = (x * 9, 55, 0)
        pos[JOINT_INDEX[f"{s}Foot"]] = (x * 9, 10, 0)
    source = [0 if c in ("Hips", "Spine", "Head") or c.endswith(("Arm", "Hand", "UpLeg", "Leg", "Foot")) else None
              for c in CANONICAL_JOINTS]
    out = synthesise_rest_positions(pos, source)
    # Spine1, Spine2, Neck spread evenly between Spine (110) and Head (170): 125, 140, 155
    assert [out[JOINT_INDEX[j], 1] for j in ("Spine1", "Spine2", "Neck")] == pytest.approx([125, 140, 155])
    # shoulders half way between the (synthesised) Spine2 and the upper arm
    assert out[JOINT_INDEX["LeftShoulder"]] == pytest.approx([10, 145, 0])
    # toes: 0.4 x shin (45 cm) forward (+Z, the rig faces +Z) and as much down
    d = TOE_FRACTION * 45
    assert out[JOINT_INDEX["RightToeBase"]] == pytest.approx([-9, 10 - d, d])


def test_rig_without_the_motion_joints_is_refused(tmp_path):
    rig = _drop(DAZ_FULL, "lForeArm", "rShin")
    names = [j[0] for j in rig]
    parents = [names.index(j[1]) if j[1] else -1 for j in rig]
    with pytest.raises(JointMappingError) as err:
        map_joints(names, parents, where="partial.bvh")
    msg = str(err.value)
    assert "partial.bvh" in msg and "'LeftForeArm'" in msg and "'RightLeg'" in msg and "--joint-map" in msg
    assert "LeftToeBase" not in msg.split("Joints found")[0]


def test_mapping_file_in_both_directions(tmp_path):
    rig = [(f"j{i}", None if p is None else f"j{[n for n, *_ in DAZ_FULL].index(p)}", o)
           for i, (n, p, o) in enumerate(DAZ_FULL)]
    names = [j[0] for j in rig]
    parents = [names.index(j[1]) if j[1] else -1 for j in rig]
    auto = map_joints([j[0] for j in DAZ_FULL], parents, warn=False)
    theirs = {names[s]: c for c, s in zip(CANONICAL_JOINTS, auto.source) if s is not None}
    f = tmp_path / "map.json"
    f.write_text(__import__("json").dumps(theirs))
    assert map_joints(names, parents, f, warn=False).source == auto.source
    g = tmp_path / "map.yaml"
    g.write_text("\n".join(f"{c}: {n}" for n, c in theirs.items()))
    assert map_joints(names, parents, g, warn=False).source == auto.source
    bad = tmp_path / "bad.yaml"
    bad.write_text("j0: Hipz\n")
    with pytest.raises(JointMappingError, match="names no canonical joint"):
        map_joints(names, parents, bad)


# ------------------------------------------------------------------------------- real rigs in ../shared
REAL = {
    "cmu": ("bvh", "cmu"),
    "bandai": ("bvh", "bandai", "dataset-1_bow_normal_001.bvh"),
    "mixamo_prefixed": ("mixamo", "motions", "Mousey", "Angry.bvh"),
    "mixamo_bare": ("mixamo", "motions", "Sporty_Granny", "Angry.bvh"),
}


def _real_clip(parts):
    p = shared_path(*parts)
    if p.is_dir():
        p = sorted(p.glob("*.bvh"))[0]
    return p


@pytest.mark.shared
@pytest.mark.parametrize("name", sorted(REAL))
def test_real_rig_retargeted_and_written_back(name, mixamo_pair, tmp_path):
    src, tgt = mixamo_pair
    path = _real_clip(REAL[name])
    # a short piece of the clip, same rig
    d = parse_bvh(path)
    short = tmp_path / f"{name}.bvh"
    text = path.read_text(errors="replace").splitlines()
    k = next(i for i, line in enumerate(text) if line.strip().upper().startswith("MOTION"))
    head = text[:k + 1] + [f"Frames: {min(40, d.num_frames)}", f"Frame Time: {d.frame_time:.6f}"]
    body = [ln for ln in text[k + 3:] if ln.strip()][:min(40, d.num_frames)]
    short.write_text("\n".join(head + body) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", JointMapWarning)
        motion, out, back = _roundtrip(short, src, tgt, tmp_path)
    _assert_same_rig(short, back)
    for j in motion.joint_map.synthesised:
        k = JOINT_INDEX[j]
        assert torch.allclose(out.rotations[:, k], IDENTITY_6D.expand_as(out.rotations[:, k]), atol=1e-5)
    if name.startswith("mixamo"):
        assert not motion.joint_map.synthesised


@pytest.mark.shared
def test_gltf_rig_retargeted_and_written_back(mixamo_pair, tmp_path):
    from meshret.io.gltf import read_gltf_motion

    src, tgt = mixamo_pair
    soldier = shared_path("gltf", "Soldier.glb")
    full = read_gltf_motion(soldier, animation="Walk")
    motion = full.slice(0, 30)
    char = meshret.load_character(soldier)
    out = Retargeter.copy().retarget(motion, char, tgt)
    back = tmp_path / "soldier_back.bvh"
    write_bvh_motion(back, out, full.skeleton.offsets, full.rig, full.joint_map)
    d = parse_bvh(back)
    assert d.names == full.rig.names and d.num_frames == out.num_frames
    assert out.num_frames == motion.num_frames
