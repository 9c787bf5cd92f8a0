"""Shared fixtures: the real data folder (skipped when absent), wandb disabled, small thread counts."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("WANDB_MODE", "disabled")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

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
