"""Shared fixtures: the real data folder (skipped when absent), wandb disabled, small thread counts."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

import tempfile

os.environ.setdefault("WANDB_MODE", "disabled")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# caches of derived data (sensors, FBX conversions) go to a per-run folder, never the user's home
if "MESHRET_CACHE" not in os.environ:
    import atexit
    import shutil

    os.environ["MESHRET_CACHE"] = tempfile.mkdtemp(prefix="meshret-test-cache-")
    atexit.register(shutil.rmtree, os.environ["MESHRET_CACHE"], True)  # nothing left in the temp dir

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("MESHRET_SHARED_DATA", ROOT.parent / "shared" / "data"))


def shared_path(*parts) -> Path:
    """A path under ``../shared/data``; skips the test when the folder is absent."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"real test data not found at {p} (needs ../shared/data beside the repo)")
    return p


@pytest.fixture
def shared_data() -> Path:
    return shared_path()


def mixamo_characters() -> list[str]:
    d = SHARED_DATA / "mixamo" / "characters"
    return sorted(p.stem for p in d.glob("*.npz")) if d.exists() else ["<absent>"]


def mixamo_clips() -> list[str]:
    d = SHARED_DATA / "mixamo" / "motions"
    return sorted(f"{p.parent.name}/{p.name}" for p in d.glob("*/*.bvh")) if d.exists() else ["<absent>"]


TINY_DATA = ["data.dataset.n_characters=4", "data.dataset.variations=1", "data.dataset.workers=1",
             "data.batch_size=2", "data.window=8", "data.epoch_length=4", "data.val_per_split=2",
             "data.split.unseen_characters=0.25", "data.split.unseen_motions=0.2"]
TINY_MODEL = ["model.d_model=16", "model.layers=1", "model.heads=2", "model.ff=16", "model.pointnet_layers=3",
              "discriminator.channels=8", "discriminator.layers=1", "field.L=4"]
TINY_TRAINER = ["trainer.max_steps=-1", "trainer.max_epochs=1", "trainer.limit_val_batches=1",
                "trainer.enable_progress_bar=false", "threads=1"]


@pytest.fixture(scope="session")
def tiny_data_root(tmp_path_factory):
    """A session-wide data cache with the tiny procedural dataset built once (4 bodies x 1 variation)."""
    root = tmp_path_factory.mktemp("meshret-data")
    os.environ["MESHRET_DATA"] = str(root)
    os.environ.setdefault("MESHRET_CACHE", str(tmp_path_factory.mktemp("meshret-cache")))
    from meshret.procedural.build import ProceduralConfig, build_procedural

    # two bodies at a time on the 2-core CI machine (each body is built from its own seed: the same data)
    build_procedural(ProceduralConfig(n_characters=4, variations=1), root, workers=2, progress=False)
    return root


@pytest.fixture(scope="session")
def tiny_library(tiny_data_root):
    """The tiny procedural dataset's motion library (characters and clips), built once per session."""
    from meshret.config import load_recipe, to_plain
    from meshret.data.build import make_datamodule

    overrides = [o if o.startswith("+") else "+" + o for o in TINY_DATA]
    dm = make_datamodule(to_plain(load_recipe("meshret", overrides)))
    dm.setup()
    return dm.library
