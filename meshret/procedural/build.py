"""The embedded default dataset: procedural bodies performing procedural contact-rich actions.

``build_procedural(...)`` generates ``n_characters`` bodies (:mod:`meshret.procedural.bodies`) and, on each
of them, every (action, variation) of :mod:`meshret.procedural.actions` solved on that body
(:mod:`meshret.procedural.solve`), at 30 fps. A clip whose contact cannot be reached on a body (a short-armed
body and the back of its head), or that still puts :data:`MAX_ARM_INSIDE` or more of an arm's
vertices inside the rest of the body on a checked frame, is left out for that body and listed in the
index with the reason, so every clip that exists is a valid ground truth for every other body that
has the same (action, variation). The check is the one an animator's review would make, with the
metric of :func:`meshret.metrics.penetration.penetration` on every :data:`CHECK_EVERY`-th frame.

The result lives in a versioned cache folder (``$MESHRET_DATA`` or ``~/.cache/meshret/data``) named by
the generator version and a hash of the settings; re-running reuses it, and a changed generator
version, seed or setting builds a new one. Files are written atomically, and the index last, so an
interrupted build is never mistaken for a finished one; run again, it builds only the bodies it had not
finished (each finished body leaves a record in ``bodies/``). The version hashes the modules that make the
data (:data:`GENERATOR_MODULES`), not this file's orchestration.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from ..atomic import atomic_write_text
from ..character import Character
from .actions import ACTIONS
from .body_clips import CHECK_EVERY, MAX_ARM_INSIDE, body_name, build_body  # noqa: F401 (re-exported)

GENERATOR_SERIES = "1"
#: The modules whose code decides the data; their hash is in every cache folder's name. The build's
#: orchestration (this file: workers, progress, resuming) is not among them.
GENERATOR_MODULES = ("shapes.py", "layout.py", "bodies.py", "sdf.py", "actions.py", "body_model.py", "solve.py",
                     "synth.py", "body_clips.py")


def _generator_version() -> str:
    """The series plus a hash of the generator's own source files: any change to them rebuilds."""
    here = Path(__file__).parent
    h = hashlib.sha1()
    for mod in GENERATOR_MODULES:
        f = here / mod
        if f.exists():
            h.update(f.read_bytes())
    return f"{GENERATOR_SERIES}.{h.hexdigest()[:8]}"


GENERATOR_VERSION = _generator_version()


@dataclass
class ProceduralConfig:
    """Settings of the embedded dataset (the defaults build the paper-sized default)."""

    n_characters: int = 24
    actions: list[str] = field(default_factory=lambda: list(ACTIONS))
    variations: int = 3
    seed: int = 0
    resolution: int | None = None
    duration: tuple[float, float] = (2.0, 4.0)
    fps: float = 30.0

    def key(self) -> str:
        blob = json.dumps({**asdict(self), "version": GENERATOR_VERSION}, sort_keys=True)
        return f"procedural-v{GENERATOR_SERIES}-s{self.seed}-{hashlib.sha1(blob.encode()).hexdigest()[:10]}"


def data_root() -> Path:
    return Path(os.environ.get("MESHRET_DATA", Path.home() / ".cache" / "meshret" / "data"))


def _run_job(job):
    """Worker: one body and all its clips (runs in a subprocess); returns ``(index, record)``."""
    torch.set_num_threads(1)
    return job[0], build_body(*job)


def _ignore_sigint() -> None:
    """Pool initializer: Ctrl-C reaches the workers too (one process group); only the parent handles it
    (it stops the pool), so the terminal gets one message, not a traceback per worker."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _built_record(out: Path, index: int, style: str) -> dict | None:
    """The record of body ``index`` if an earlier, interrupted build finished it (its record, character
    and clips files all there), else None."""
    name = body_name(index, style)
    record = out / "bodies" / f"{name}.json"
    if not (record.exists() and (out / "characters" / f"{name}.pt").exists()
            and (out / "clips" / f"{name}.pt").exists()):
        return None
    try:
        return json.loads(record.read_text())
    except (OSError, ValueError):  # a record is written atomically, but a hand-edited one is rebuilt
        return None


def build_procedural(cfg: ProceduralConfig | None = None, root: Path | None = None, *, workers: int | None = None,
                     progress: bool = True, force: bool = False) -> Path:
    """Build (or reuse) the procedural dataset; returns its folder (holding ``index.json``).

    An interrupted build resumes: each finished body leaves ``bodies/NAME.json`` beside its character
    and clips files, and a later call with the same settings builds only the bodies without one
    (``force`` rebuilds them all)."""
    from ..progress import progress_bar
    from .bodies import population_shapes

    cfg = cfg or ProceduralConfig()
    out = Path(root or data_root()) / cfg.key()
    index_path = out / "index.json"
    if index_path.exists() and not force:
        return out
    for sub in ("characters", "clips", "bodies"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    # what an unfinished folder was started with (``meshret data clean`` tells a stale one from a resumable one)
    atomic_write_text(out / "build.json", json.dumps({"generator_version": GENERATOR_VERSION, "config": asdict(cfg)},
                                                     indent=1))
    shapes = population_shapes(cfg.n_characters, cfg.seed)
    results, jobs = {}, []  # results: body index -> its record
    for i, (style, shape) in enumerate(shapes):
        record = None if force else _built_record(out, i, style)
        if record is not None:
            results[i] = record
        else:
            jobs.append((i, style, shape, asdict(cfg), str(out)))
    if results and progress:
        print(f"meshret data make: resuming {out}: {len(results)} of {len(shapes)} bodies already built",
              file=sys.stderr, flush=True)
    workers = max(1, workers if workers is not None else min(len(jobs), os.cpu_count() or 1, 4))
    t0 = time.time()
    # a bar on a terminal, a line per finished body off one (a log file, CI: tqdm's carriage returns
    # would make one unreadable line at the end)
    bar = progress_bar(total=len(shapes), initial=len(results), desc="meshret data make", unit="body",
                       disable=not progress)

    def finished(i: int, record: dict) -> None:
        results[i] = record
        atomic_write_text(out / "bodies" / f"{record['name']}.json", json.dumps(record, indent=1))
        bar.set_postfix_str(f"{record['name']}: {record['clips']} clips")
        bar.update(1)

    try:
        if workers > 1 and len(jobs) > 1:
            import multiprocessing as mp

            with mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer=_ignore_sigint) as pool:
                for i, record in pool.imap_unordered(_run_job, jobs):
                    finished(i, record)
        else:
            for job in jobs:
                finished(*_run_job(job))
    except KeyboardInterrupt:
        bar.close()
        print(f"meshret data make: stopped with {len(results)} of {len(shapes)} bodies built, kept in {out}; "
              "the same command again builds the rest", file=sys.stderr, flush=True)
        raise
    bar.close()
    index = {"generator_version": GENERATOR_VERSION, "config": asdict(cfg),
             "characters": sorted(results.values(), key=lambda r: r["name"]),
             "build_seconds": round(time.time() - t0, 1), "resumed_bodies": len(shapes) - len(jobs)}
    atomic_write_text(index_path, json.dumps(index, indent=1))
    return out


def load_index(folder: Path) -> dict:
    return json.loads((Path(folder) / "index.json").read_text())


def load_procedural_character(folder: Path, name: str) -> Character:
    return Character.from_dict(torch.load(Path(folder) / "characters" / f"{name}.pt", weights_only=True))


def load_procedural_clips(folder: Path, name: str) -> dict:
    return torch.load(Path(folder) / "clips" / f"{name}.pt", weights_only=True)
