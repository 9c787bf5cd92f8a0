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
interrupted build is never mistaken for a finished one.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from ..atomic import atomic_torch_save, atomic_write_text
from ..character import Character
from .actions import ACTIONS, plan

GENERATOR_SERIES = "1"
#: Largest share of arm vertices inside the rest of the body a kept clip may have on a checked frame.
MAX_ARM_INSIDE = 0.01
#: The builder's penetration check poses every this many frames of each clip.
CHECK_EVERY = 3


def _generator_version() -> str:
    """The series plus a hash of the generator's own source files: any change to them rebuilds."""
    here = Path(__file__).parent
    h = hashlib.sha1()
    for mod in ("shapes.py", "layout.py", "bodies.py", "sdf.py", "actions.py", "body_model.py", "solve.py", "synth.py",
                "build.py"):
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


def _build_character(args):
    """Worker: one body and all its clips (runs in a subprocess)."""
    index, style, shape, cfg_dict, out_dir = args
    torch.set_num_threads(1)
    from .bodies import make_character
    from .solve import BodyModel
    from .synth import synthesize

    from ..metrics.penetration import motion_penetration

    cfg = ProceduralConfig(**cfg_dict)
    ch = make_character(shape, seed=cfg.seed * 1000 + index, name=f"proc_{index:03d}_{style}", resolution=cfg.resolution)
    body = BodyModel(ch)
    clips, dropped = [], []
    for action in cfg.actions:
        for v in range(cfg.variations):
            p = plan(action, v, seed=cfg.seed, duration=tuple(cfg.duration))
            clip = synthesize(body, p, fps=cfg.fps)
            if clip.goal_error > 1.0:
                dropped.append({"action": action, "variation": v, "reason": "contact out of reach",
                                "goal_error": clip.goal_error})
                continue
            inside = float(motion_penetration(ch, clip.motion, CHECK_EVERY)[1].ratio.max())
            if inside >= MAX_ARM_INSIDE:
                dropped.append({"action": action, "variation": v, "reason": "arm inside the body",
                                "goal_error": clip.goal_error, "arm_inside": round(inside, 4)})
                continue
            clips.append({"action": action, "variation": v, "motion": f"{action}_{v:02d}", "contact": p.contact,
                          "root": clip.motion.root, "rotations": clip.motion.rotations,
                          "contact_frames": clip.contact_frames, "goal_error": clip.goal_error,
                          "arm_inside": inside})
    out = Path(out_dir)
    atomic_torch_save(ch.to_dict(), out / "characters" / f"{ch.name}.pt")
    atomic_torch_save({"character": ch.name, "fps": cfg.fps, "clips": clips}, out / "clips" / f"{ch.name}.pt")
    return {"name": ch.name, "style": style, "height": ch.height, "vertices": ch.num_vertices,
            "clips": len(clips), "dropped": dropped}


def build_procedural(cfg: ProceduralConfig | None = None, root: Path | None = None, *, workers: int | None = None,
                     progress: bool = True, force: bool = False) -> Path:
    """Build (or reuse) the procedural dataset; returns its folder (holding ``index.json``)."""
    from ..progress import progress_bar
    from .bodies import population_shapes

    cfg = cfg or ProceduralConfig()
    out = Path(root or data_root()) / cfg.key()
    index_path = out / "index.json"
    if index_path.exists() and not force:
        return out
    (out / "characters").mkdir(parents=True, exist_ok=True)
    (out / "clips").mkdir(parents=True, exist_ok=True)
    shapes = population_shapes(cfg.n_characters, cfg.seed)
    jobs = [(i, style, shape, asdict(cfg), str(out)) for i, (style, shape) in enumerate(shapes)]
    workers = workers if workers is not None else min(len(jobs), os.cpu_count() or 1, 4)
    t0 = time.time()
    results = []
    # a bar on a terminal, a line per finished body off one (a log file, CI: tqdm's carriage returns
    # would make one unreadable line at the end)
    bar = progress_bar(total=len(jobs), desc="meshret data make", unit="body", disable=not progress)
    if workers > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(workers) as pool:
            for r in pool.imap_unordered(_build_character, jobs):
                results.append(r)
                bar.set_postfix_str(f"{r['name']}: {r['clips']} clips")
                bar.update(1)
    else:
        for job in jobs:
            r = _build_character(job)
            results.append(r)
            bar.set_postfix_str(f"{r['name']}: {r['clips']} clips")
            bar.update(1)
    bar.close()
    results.sort(key=lambda r: r["name"])
    index = {"generator_version": GENERATOR_VERSION, "config": asdict(cfg), "characters": results,
             "build_seconds": round(time.time() - t0, 1)}
    atomic_write_text(index_path, json.dumps(index, indent=1))
    return out


def load_index(folder: Path) -> dict:
    return json.loads((Path(folder) / "index.json").read_text())


def load_procedural_character(folder: Path, name: str) -> Character:
    return Character.from_dict(torch.load(Path(folder) / "characters" / f"{name}.pt", weights_only=True))


def load_procedural_clips(folder: Path, name: str) -> dict:
    return torch.load(Path(folder) / "clips" / f"{name}.pt", weights_only=True)
