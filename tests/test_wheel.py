"""The built wheel, installed into a fresh virtual environment, finds every recipe and sweep and trains.

The wheel is built from this checkout without build isolation (offline); the fresh environment gets
the wheel alone (``--no-deps``) and borrows the dependencies of the running interpreter through a
``.pth`` line naming its site-packages (a plain path line: the editable install there is not
activated, so ``import meshret`` can only find the wheel's copy).
"""

import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

from tests.conftest import TINY_DATA, TINY_MODEL

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd, cwd, env=None, timeout=600):
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise AssertionError(f"{' '.join(map(str, cmd))} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n"
                             f"{proc.stderr[-3000:]}")
    return proc


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(bin folder, env) of a fresh virtual environment holding the wheel built from this checkout."""
    tmp = tmp_path_factory.mktemp("wheel")
    try:
        import setuptools  # noqa: F401

        isolation = ["--no-build-isolation"]
    except ImportError:  # pragma: no cover - pip then fetches the build backend itself
        isolation = []
    # a copy, so the build leaves no build/ or egg-info folder in the checkout (a folder named "src"
    # trips setuptools' layout discovery)
    src = tmp / "checkout"
    shutil.copytree(ROOT / "meshret", src / "meshret", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    clean = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", *isolation, "-w", tmp / "dist", src], cwd=tmp, env=clean)
    wheels = list((tmp / "dist").glob("meshret-*.whl"))
    assert len(wheels) == 1, wheels
    env_dir = tmp / "venv"
    venv.create(env_dir, with_pip=False)
    py = env_dir / ("Scripts" if os.name == "nt" else "bin") / "python"
    site = Path(_run([py, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], cwd=tmp).stdout.strip())
    # without PYTHONPATH: pip must not take a checkout on the path for an installed meshret
    _run([sys.executable, "-m", "pip", "--python", py, "install", "--no-deps", "--no-index", wheels[0]], cwd=tmp,
         env=clean)
    (site / "_meshret_test_deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    env = dict(clean)
    env.update(WANDB_MODE="disabled", OMP_NUM_THREADS="1", MESHRET_NO_PLUGINS="1")
    return py.parent, env, wheels[0]


def _shipped(folder):
    return sorted(p.stem for p in (ROOT / "meshret" / folder).glob("*.yaml"))


@pytest.mark.slow
def test_the_wheel_holds_every_recipe_and_sweep(installed):
    _, _, wheel = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    for folder in ("recipes", "sweeps"):
        assert _shipped(folder)
        for stem in _shipped(folder):
            assert f"meshret/{folder}/{stem}.yaml" in names


@pytest.mark.slow
def test_installed_wheel_lists_recipes_finds_sweeps_and_fits(installed, tiny_data_root, tmp_path):
    bin_dir, env, _ = installed
    env = dict(env, MESHRET_DATA=str(tiny_data_root))
    where = _run([bin_dir / "python", "-c", "import meshret; print(meshret.__file__)"], cwd=tmp_path, env=env)
    assert str(bin_dir.parent) in where.stdout and str(ROOT) not in where.stdout  # the wheel's copy, not this tree
    listed = _run([bin_dir / "meshret", "recipes"], cwd=tmp_path, env=env).stdout
    for name in _shipped("recipes"):
        assert any(line.split()[:1] == [name] for line in listed.splitlines()), (name, listed)
    code = ("from meshret.sweep import load_sweep, make_points, validate_points; import sys\n"
            "for n in sys.argv[1:]:\n    s = load_sweep(n); p = make_points(s); validate_points(p); print(n, s.name, len(p))")
    out = _run([bin_dir / "python", "-c", code, *_shipped("sweeps")], cwd=tmp_path, env=env).stdout
    assert [line.split()[0] for line in out.splitlines()] == _shipped("sweeps")
    assert all(int(line.split()[2]) > 0 for line in out.splitlines())
    run_dir = tmp_path / "runs"
    _run([bin_dir / "meshret", "fit", "recipe=quickstart", *TINY_DATA, *TINY_MODEL, "trainer.max_steps=2",
          "trainer.max_epochs=-1", "trainer.limit_val_batches=1", "trainer.enable_progress_bar=false", "threads=1",
          f"run_dir={run_dir}", "run_name=wheel"], cwd=tmp_path, env=env)
    assert (run_dir / "wheel" / "checkpoints" / "last.ckpt").is_file()
