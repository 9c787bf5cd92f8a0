"""``meshret inspect`` on one file of every format; FBX through the optional extra."""

import os

import pytest

import meshret
from meshret.cli.inspect import describe
from meshret.io.fbx import fbx_available
from tests.conftest import shared_path

needs_fbx = pytest.mark.skipif(not fbx_available(), reason="FBX needs Blender's bpy: pip install 'meshret[fbx]' "
                                                           "or set MESHRET_BPY_PYTHON")


@pytest.mark.parametrize("parts", [("mixamo", "characters", "Mousey.npz"), ("gltf", "Soldier.glb"),
                                   ("gltf", "SimpleSkinning.gltf"), ("bvh", "cmu", "dme_example.bvh"),
                                   ("bvh", "bandai", "dataset-1_bow_normal_001.bvh")])
def test_inspect_names_the_mapping(parts):
    text = describe(shared_path(*parts))
    assert "format:" in text
    if parts[-1] == "SimpleSkinning.gltf":
        assert "cannot map" in text and "LeftHand" in text  # 3 joints: the missing canonical ones are listed
    else:
        assert "LeftForeArm" in text and "<-" in text
    if parts[-1].endswith(".glb"):
        assert "Walk" in text and "animations: 4" in text
        assert "facing: -Z in the file (read turned 180° about Y to face +Z)" in text  # Soldier.glb faces -Z
    elif parts[-1] != "SimpleSkinning.gltf":
        assert "facing: +Z" in text
        assert "rest: T-pose (arms within 15° of horizontal)" in text
    if parts[-1].endswith(".bvh"):
        assert "frames at" in text


def test_inspect_cli_and_diagnosis(tmp_path):
    import json
    import subprocess
    import sys

    clip = shared_path("mixamo", "motions", "Mousey", "Angry.bvh")
    char = shared_path("mixamo", "characters", "Mousey.npz")
    out = tmp_path / "diag.json"
    proc = subprocess.run([sys.executable, "-m", "meshret", "inspect", str(clip), "--character", str(char),
                           "--step", "60", "--json", str(out)], capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert proc.returncode == 0, proc.stderr
    assert "PENETRATING" in proc.stdout
    data = json.loads(out.read_text())
    assert data["summary"]["penetrating"] and len(data["ratio"]) == len(data["frames"])


@needs_fbx
@pytest.mark.parametrize("name", ["Clapping_Crowd.fbx", "SPY_T_MASTER_RIGED_spys.fbx"])
def test_fbx_characters_load(name):
    """Both FBX characters come through Blender 10x off their declared unit: read person sized, with a warning."""
    with pytest.warns(UserWarning, match=f"{name}: the figure is .* so it is read x10"):
        ch = meshret.load_character(shared_path("fbx", name))
    assert ch.num_vertices > 100 and ch.joint_map is not None
    assert 100 < float(ch.height) < 200  # spy 188.8 cm, crowd 108.3 cm (before: 18.9 and 1,083)


@needs_fbx
@pytest.mark.parametrize("name", ["Clapping_spys.fbx", "Clapping_Crowd.fbx", "Sitting_Clap_Crowd.fbx"])
def test_fbx_motions_load(name):
    m = meshret.load_motion(shared_path("fbx", name))
    assert m.num_frames > 10 and m.rotations.shape[1] == 22
    assert 25 < float(m.root[:, 1].median()) < 100  # hips in cm: 71.8 (spy), 55.9 standing, 33.5 sitting (crowd)


def test_fbx_without_bpy_is_a_clear_error(monkeypatch, tmp_path):
    from meshret.errors import OptionalDependencyError
    import meshret.io.fbx as fbx

    monkeypatch.setattr(fbx, "bpy_python", lambda: None)
    f = tmp_path / "x.fbx"
    f.write_bytes(b"Kaydara FBX Binary  \x00")
    with pytest.raises(OptionalDependencyError, match="meshret\\[fbx\\]"):
        meshret.load_character(f)


@needs_fbx
def test_inspect_fbx_names_the_mapping():
    text = describe(shared_path("fbx", "Clapping_Crowd.fbx"))
    assert "format: FBX" in text and "LeftForeArm" in text and "<-" in text and "frames at" in text
    assert "rest: arms raised to the T-pose (mixamorig:LeftArm 37.8°, mixamorig:RightArm 37.8°)" in text
