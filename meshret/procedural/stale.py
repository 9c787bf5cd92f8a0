"""Dataset folders in the cache that the current generator no longer reads (``meshret data clean``).

A folder's name holds a hash of its settings and of the generator's source (:meth:`ProceduralConfig.key`),
so a change to the generator builds a new folder and leaves the old one (tens to hundreds of MB) behind.
A folder is *stale* when its ``index.json`` (a finished build) or ``build.json`` (written when a build
starts) names another generator version than this code's; a folder with neither (an unfinished build
from before ``build.json`` existed) is *unknown* and left alone, as is anything that is not a
``procedural-v*`` folder.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class CachedDataset:
    """One ``procedural-v*`` folder of the cache: ``status`` is ``current``, ``stale`` or ``unknown``;
    ``version`` the generator version it names (None: unknown); ``config`` the settings its record names
    (``ProceduralConfig`` as a dict; empty: unknown); ``finished`` whether it has its index; ``size`` bytes
    on disk."""

    path: Path
    status: str
    version: str | None
    config: dict
    finished: bool
    size: int


def folder_bytes(folder: Path) -> int:
    """Bytes of the regular files under ``folder`` (links not followed)."""
    total = 0
    for base, _, files in os.walk(folder):
        for f in files:
            p = Path(base) / f
            if p.is_file() and not p.is_symlink():
                total += p.stat().st_size
    return total


def _record(folder: Path) -> tuple[str | None, dict]:
    """(generator version, settings) a folder's index (a finished build) or build record names, else (None, {})."""
    for name in ("index.json", "build.json"):
        try:
            record = json.loads((folder / name).read_text())
            config = record.get("config")
            return str(record["generator_version"]), config if isinstance(config, dict) else {}
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            continue
    return None, {}


def cached_datasets(root: Path, version: str | None = None) -> list[CachedDataset]:
    """The ``procedural-v*`` folders directly under ``root``, sorted by name, each with its status against
    ``version`` (default: this code's :data:`~meshret.procedural.build.GENERATOR_VERSION`)."""
    if version is None:
        from .build import GENERATOR_VERSION

        version = GENERATOR_VERSION
    root = Path(root)
    if not root.is_dir():
        return []
    out = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir() and not p.is_symlink()
                         and p.name.startswith("procedural-v")):
        named, config = _record(folder)
        status = "unknown" if named is None else ("current" if named == version else "stale")
        out.append(CachedDataset(folder, status, named, config, (folder / "index.json").is_file(),
                                 folder_bytes(folder)))
    return out
