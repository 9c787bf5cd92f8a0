"""Sample characters and clips that need no files: the embedded procedural bodies and actions.

For the README's snippet, quick checks and examples on a fresh install (no ``../shared``, no download)::

    source = meshret.samples.character("skinny")
    motion = meshret.samples.motion(source, "clap")

Both are deterministic (the same seed gives the same mesh and clip) and take a few seconds on a CPU.
"""

from __future__ import annotations


def _generator():
    """The procedural generator's modules (imported on first use: they pull in scikit-image and trimesh)."""
    from .procedural import actions, bodies, solve, synth

    return bodies, actions, solve, synth


def styles() -> list[str]:
    """The body presets :func:`character` accepts."""
    return list(_generator()[0].PRESETS)


def character(style: str = "average", seed: int = 0, name: str | None = None):
    """A skinned procedural :class:`~meshret.character.Character` (cm, Y up, facing +Z) of a preset shape."""
    bodies = _generator()[0]
    return bodies.make_character(style, seed=seed, name=name or f"sample_{style}")


def motion(character, action: str = "clap", variation: int = 0, fps: float = 30.0, seed: int = 0):
    """A procedural clip of ``action`` solved on ``character``'s own mesh (a :class:`~meshret.motion.Motion`)."""
    _, actions, solve, synth = _generator()
    clip = synth.synthesize(solve.BodyModel(character), actions.plan(action, variation, seed=seed), fps=fps)
    m = clip.motion
    m.name = f"{action}_{variation:02d}"
    return m
