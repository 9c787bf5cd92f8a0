"""Command-line paths not covered elsewhere: data make/show, recipes, --help, a successful retarget."""

import os
import subprocess
import sys

from meshret.config import list_recipes
from tests.conftest import shared_path


def cli(args, cwd, env_extra=None, timeout=600):
    env = dict(os.environ, OMP_NUM_THREADS="1", **(env_extra or {}))
    return subprocess.run([sys.executable, "-m", "meshret", *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


def test_help_lists_every_command(tmp_path):
    proc = cli(["--help"], tmp_path)
    assert proc.returncode == 0
    for cmd in ("inspect", "data", "fit", "recipes", "retarget", "evaluate", "render", "components", "sweep"):
        assert cmd in proc.stdout


def test_recipes_lists_every_recipe_with_a_description(tmp_path):
    proc = cli(["recipes"], tmp_path)
    assert proc.returncode == 0
    lines = {ln.split()[0]: ln for ln in proc.stdout.splitlines() if ln.strip()}
    assert set(lines) == set(list_recipes())
    assert all(len(ln.split()) > 2 for ln in lines.values())


def test_data_make_and_show(tiny_data_root, tmp_path):
    env = {"MESHRET_DATA": str(tiny_data_root)}
    proc = cli(["data", "make", "--tiny", "--workers", "1"], tmp_path, env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "4 bodies" in proc.stdout and "clips at 30 fps" in proc.stdout
    out = tmp_path / "sheet.png"
    proc = cli(["data", "show", "--tiny", "--out", str(out)], tmp_path, env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    from PIL import Image

    w, h = Image.open(out).size
    assert w > 400 and h > 300


def test_retarget_cli_writes_both_outputs(tmp_path):
    import meshret

    outs = [tmp_path / "angry_on_warrok.bvh", tmp_path / "angry_on_warrok.glb"]
    proc = cli(["retarget", "--ckpt", "none", "--refine", "1",
                "--motion", str(shared_path("mixamo", "motions", "Mousey", "Angry.bvh")),
                "--source", str(shared_path("mixamo", "characters", "Mousey.npz")),
                "--target", str(shared_path("mixamo", "characters", "Warrok_W_Kurniawan.npz")),
                "--out", *map(str, outs)], tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    m = meshret.load_motion(outs[0])
    assert m.fps == 60 and m.num_frames >= 1150
    assert meshret.load_character(outs[1]).num_vertices > 1000


def test_retarget_cli_needs_a_source_for_bvh(tmp_path):
    proc = cli(["retarget", "--ckpt", "none", "--motion", str(shared_path("mixamo", "motions", "Mousey", "Angry.bvh")),
                "--target", str(shared_path("mixamo", "characters", "Mousey.npz")), "--out", str(tmp_path / "x.bvh")],
               tmp_path)
    assert proc.returncode == 2 and "--source" in proc.stderr
    assert not (tmp_path / "x.bvh").exists()
