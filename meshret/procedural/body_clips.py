"""One body of the embedded dataset and every clip solved on it: the part of the build that makes the data.

:func:`build_body` makes body ``index`` of the population, solves every (action, variation) on its own
mesh, drops a clip it cannot keep (the reason goes in the returned record) and writes the body and its
clips atomically under ``out_dir``. The generator version (:mod:`meshret.procedural.build`) hashes this
file with the other modules whose code decides the data, and not the build's orchestration (workers,
progress, resuming), so a change to how the build runs does not rebuild every user's cache.
"""

from __future__ import annotations

from pathlib import Path

import torch

from ..atomic import atomic_torch_save

#: Largest share of arm vertices inside the rest of the body a kept clip may have on a checked frame.
MAX_ARM_INSIDE = 0.01
#: The builder's penetration check poses every this many frames of each clip.
CHECK_EVERY = 3


def body_name(index: int, style: str) -> str:
    """The file stem of body ``index`` of the population (``proc_007_slim``)."""
    return f"proc_{index:03d}_{style}"


def build_body(index: int, style: str, shape, cfg: dict, out_dir: str | Path) -> dict:
    """Body ``index`` (``style``, ``shape`` from ``population_shapes``) and its clips; ``cfg`` is an
    ``asdict(ProceduralConfig)``. Writes ``characters/NAME.pt`` and ``clips/NAME.pt`` under ``out_dir``
    (the folders exist) and returns the body's record for ``index.json``: name, style, height (cm),
    vertices, the number of clips kept and the dropped ones with their reasons."""
    from ..metrics.penetration import motion_penetration
    from .actions import plan
    from .bodies import make_character
    from .solve import BodyModel
    from .synth import synthesize

    ch = make_character(shape, seed=cfg["seed"] * 1000 + index, name=body_name(index, style),
                        resolution=cfg["resolution"])
    body = BodyModel(ch)
    clips, dropped = [], []
    for action in cfg["actions"]:
        for v in range(cfg["variations"]):
            p = plan(action, v, seed=cfg["seed"], duration=tuple(cfg["duration"]))
            clip = synthesize(body, p, fps=cfg["fps"])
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
    atomic_torch_save({"character": ch.name, "fps": cfg["fps"], "clips": clips}, out / "clips" / f"{ch.name}.pt")
    return {"name": ch.name, "style": style, "height": ch.height, "vertices": ch.num_vertices,
            "clips": len(clips), "dropped": dropped}
