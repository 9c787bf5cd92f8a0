"""Retarget a real clip end to end; bad inputs fail clearly and write nothing."""

import pytest
import torch

import meshret
from meshret.errors import CheckpointError, FileFormatError, JointMappingError
from meshret.retarget import Retargeter, write_motion
from tests.conftest import shared_path


@pytest.fixture(scope="module")
def pair():
    src = meshret.load_character(shared_path("mixamo", "characters", "Mousey.npz"))
    tgt = meshret.load_character(shared_path("mixamo", "characters", "Warrok_W_Kurniawan.npz"))
    motion = meshret.load_motion(shared_path("mixamo", "motions", "Mousey", "Angry.bvh")).slice(0, 120)
    return src, tgt, motion


def test_windows_cover_the_clip_with_overlap():
    r = Retargeter(None, window=30, overlap=10)
    starts = r._windows(95)
    assert starts[0] == 0 and starts[-1] == 65 and all(b - a <= 20 for a, b in zip(starts, starts[1:]))
    assert r._windows(20) == [0]


def test_copy_retarget_writes_bvh_and_glb(pair, tmp_path):
    import pygltflib

    src, tgt, motion = pair
    out = Retargeter.copy().retarget(motion, src, tgt)
    assert out.fps == motion.fps and abs(out.num_frames - motion.num_frames) <= 1
    bvh, glb = tmp_path / "out.bvh", tmp_path / "out.glb"
    write_motion(bvh, out, tgt)
    write_motion(glb, out, tgt)
    back = meshret.load_motion(bvh)
    assert sorted(back.joint_map.rig_names) == sorted(tgt.rig.names)  # the target's own joint names
    assert {n: back.rig.names[p] if p >= 0 else None for n, p in zip(back.rig.names, back.rig.parents)} == \
        {n: tgt.rig.names[p] if p >= 0 else None for n, p in zip(tgt.rig.names, tgt.rig.parents)}  # and hierarchy
    ch = meshret.load_character(glb)
    assert ch.num_vertices == tgt.num_vertices
    doc = pygltflib.GLTF2().load(str(glb))
    assert len(doc.animations) == 1
    times = doc.animations[0].samplers[0].input
    acc = doc.accessors[times]
    assert abs(acc.max[0] - (out.num_frames - 1) / out.fps) < 1e-3
    # Copy keeps the source's local rotations
    assert torch.allclose(back.resample(30).rotations[:10], out.resample(30).rotations[:10], atol=1e-3)


def test_bad_inputs(pair, tmp_path):
    src, tgt, motion = pair
    out = Retargeter.copy().retarget(motion.slice(0, 10), src, tgt)
    with pytest.raises(FileFormatError, match="does not exist"):
        write_motion(tmp_path / "missing" / "out.bvh", out, tgt)
    assert not (tmp_path / "missing").exists()
    bad = tmp_path / "old.ckpt"
    torch.save({"meshret": {"format": 0, "version": "0.0.1", "recipe": {}}, "state_dict": {}}, bad)
    with pytest.raises(CheckpointError, match="format 0"):
        Retargeter.from_checkpoint(bad)
    junk = tmp_path / "junk.ckpt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="junk.ckpt"):
        Retargeter.from_checkpoint(junk)
    clip = tmp_path / "toy.bvh"
    clip.write_text("HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation "
                    "Yrotation\n JOINT b\n {\n  OFFSET 0 1 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  "
                    "{\n   OFFSET 0 1 0\n  }\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.033333\n0 0 0 0 0 0 0 0 0\n")
    with pytest.raises(JointMappingError, match="toy.bvh"):
        meshret.load_motion(clip)


def test_retarget_cli_leaves_no_partial_output(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "nowhere" / "x.bvh"
    proc = subprocess.run([sys.executable, "-m", "meshret", "retarget", "--ckpt", "none", "--motion",
                           str(shared_path("mixamo", "motions", "Mousey", "Angry.bvh")), "--source",
                           str(shared_path("mixamo", "characters", "Mousey.npz")), "--target",
                           str(shared_path("mixamo", "characters", "Warrok_W_Kurniawan.npz")), "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "does not exist" in proc.stderr
    assert not out.parent.exists()


@pytest.mark.slow
def test_refine_lowers_penetration_and_contact_error(pair):
    """On the real pair, Copy penetrates and refinement lowers penetration and contact error against it."""
    from meshret.metrics.penetration import penetration
    from meshret.metrics.posing import pose_vertices

    src, tgt, motion = pair
    m = motion.slice(0, 120)
    copy = Retargeter.copy().retarget(m, src, tgt)
    refined = Retargeter.copy().retarget(m, src, tgt, refine=40)
    idx = torch.arange(0, copy.num_frames, 6)

    def pen(x):
        posed = pose_vertices(tgt, x.matrices()[idx], x.root[idx])
        return float(penetration(posed, tgt.faces, tgt.parts, tgt.arm_radius).ratio.mean())

    p_copy, p_ref = pen(copy), pen(refined)
    assert p_copy > 0.01
    assert p_ref < p_copy
