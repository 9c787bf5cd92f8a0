"""Teacher pairs: real clips retargeted by the refinement, as paired targets a network learns to produce
in one pass (issue 14: the network amortises :mod:`meshret.refine`).

Dataset type ``refined_pairs``, a part of a ``combined`` node placed after the parts whose characters
and clips it uses. For each clip performed by one of ``performers`` whose motion is not in
``exclude_motions``, ``per_clip`` target characters drawn (seeded) from ``targets`` (never the performer)
get the clip retargeted by Copy + refinement (``steps`` at most, ``options`` as
:class:`~meshret.refine.RefineOptions`). The results become the ground truth of those (clip, target)
training items (:attr:`~meshret.data.library.MotionLibrary.teachers`); the clips themselves are not new
sources. Held-out characters and motions must be left out of ``targets`` and ``performers`` /
``exclude_motions`` (the recipe passes its split), or they would leak into training. ``sources``
(glob patterns on the clip's file) and ``max_clips`` pick a subset. ``place_arms`` (True, or a dict of
:class:`~meshret.nets.arm_placement.PlacementOptions`) runs the arm placement on Copy before the
refinement; with ``store_base`` the placed pose itself is kept beside the refined one (the record's
``base_rotations``): what a network trained after that placement (``meshret_light_after_stage``,
:mod:`meshret.nets.after_stage`) starts from, so it learns the refinement's change to the placed pose.

Each pair is cached on disk (``$MESHRET_CACHE/teacher`` or ``~/.cache/meshret/teacher``, one ``.pt``
of ``rotations`` (T, 22, 6) and ``root`` (T, 3) cm, with ``store_base`` also ``base_rotations``), keyed by the clip's content, both characters'
digests, the options, the package version and a digest of the refinement's source files
(:func:`refinement_code_digest`: changing :mod:`meshret.refine` without a version bump refines again
instead of reusing stale pairs), so a rerun (or a resumed ``meshret fit``) refines nothing
twice. The refinement costs about 0.7 s per second of motion on this project's 2-core CPU.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from pathlib import Path

import numpy as np
import torch

from .atomic import atomic_torch_save
from .data.library import ClipRecord, MotionLibrary
from .registry import DATASETS


def teacher_cache_dir() -> Path:
    """``$MESHRET_CACHE/teacher``, or ``~/.cache/meshret/teacher``."""
    env = os.environ.get("MESHRET_CACHE")
    return (Path(env) if env else Path.home() / ".cache" / "meshret") / "teacher"


@functools.lru_cache(maxsize=1)
def refinement_code_digest() -> str:
    """SHA-1 of the source files whose code decides a teacher pair: ``meshret/refine/*.py``,
    ``body_sdf.py``, ``nets/arm_placement.py``, ``retarget.py`` (Copy, the route through placement and
    refinement), ``rotations.py`` and ``kinematics.py``. Any edit there refines the pairs again (16–25
    minutes for the recipe's 153), which is cheaper than training on pairs the code no longer makes."""
    here = Path(__file__).resolve().parent
    files = sorted((here / "refine").glob("*.py")) + [here / n for n in
                                                      ("body_sdf.py", "nets/arm_placement.py", "retarget.py",
                                                       "rotations.py", "kinematics.py")]
    h = hashlib.sha1()
    for f in files:
        if f.exists():
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def teacher_key(clip: ClipRecord, source, target, steps: int, options: dict, place_arms: bool | dict) -> str:
    """Content key of one teacher pair (clip motion, both characters, refinement settings, version and
    the refinement's code digest)."""
    from .version import __version__

    h = hashlib.sha1()
    h.update(clip.rotations.detach().cpu().numpy().astype(np.float32).tobytes())
    h.update(clip.root.detach().cpu().numpy().astype(np.float32).tobytes())
    arms = json.dumps(place_arms, sort_keys=True) if isinstance(place_arms, dict) else str(place_arms)
    h.update(f"{clip.fps}|{source.digest()}|{target.digest()}|{steps}|{arms}|{__version__}|"
             f"{refinement_code_digest()}".encode())
    h.update(json.dumps(options, sort_keys=True, default=str).encode())
    return h.hexdigest()[:20]


def choose_pairs(clips: list[ClipRecord], performers, targets, per_clip: int, exclude_motions=(), seed: int = 0,
                 max_clips: int | None = None, sources=None) -> list[tuple[int, str]]:
    """``(clip index, target name)`` of the teacher pairs, seeded: ``per_clip`` distinct targets per
    eligible clip (performed by one of ``performers``, motion not excluded, its ``source`` matching one
    of the ``sources`` glob patterns when given), at most ``max_clips`` clips."""
    from fnmatch import fnmatch

    performers, excluded = set(performers), set(exclude_motions or ())
    eligible = [i for i, c in enumerate(clips) if c.character in performers and c.motion not in excluded
                and (not sources or any(fnmatch(c.source, pat) for pat in sources))]
    rng = np.random.default_rng(seed)
    if max_clips is not None and len(eligible) > max_clips:
        eligible = sorted(rng.choice(eligible, size=max_clips, replace=False).tolist())
    pairs = []
    for i in eligible:
        pool = [t for t in targets if t != clips[i].character]
        if not pool:
            continue
        pick = rng.choice(len(pool), size=min(per_clip, len(pool)), replace=False)
        pairs.extend((i, pool[k]) for k in sorted(pick.tolist()))
    return pairs


@DATASETS.register("refined_pairs")
def refined_pairs(library: MotionLibrary, performers: list[str], targets: list[str], per_clip: int = 2,
                  steps: int = 80, options: dict | None = None, place_arms: bool | dict = False,
                  exclude_motions: list[str] | None = None, max_clips: int | None = None, seed: int = 0,
                  sources: list[str] | None = None, root: str | None = None, progress: bool = True,
                  store_base: bool = False) -> MotionLibrary:
    """Teacher pairs over ``library`` (the characters and clips of the ``combined`` parts before this one).

    Returns a library with no characters and no clips whose ``teachers`` map ``(clip.source, target)``
    to the refined :class:`ClipRecord` (same frames and fps as the source clip).
    """
    from .errors import ConfigError
    from .motion import Motion
    from .progress import progress_bar
    from .retarget import Retargeter

    unknown = sorted((set(performers) | set(targets)) - set(library.characters))
    if unknown:
        raise ConfigError(f"refined_pairs: characters {unknown} are not in the parts before it "
                          f"({sorted(library.characters)})")
    options = dict(options or {})
    if not isinstance(place_arms, bool):  # a recipe node: plain options, checked by the placement
        place_arms = dict(place_arms)
    if store_base and not place_arms:
        raise ConfigError("refined_pairs.store_base: needs place_arms (the base is Copy through the placement)")
    pairs = choose_pairs(library.clips, performers, targets, per_clip, exclude_motions, seed, max_clips, sources)
    folder = Path(root) if root else teacher_cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    copy = Retargeter.copy()
    teachers = {}
    bar = progress_bar(total=len(pairs), desc="meshret teacher pairs (refine)", unit="pair", disable=not progress)
    for i, tname in pairs:
        clip = library.clips[i]
        src, tgt = library.characters[clip.character], library.characters[tname]
        path = folder / f"{teacher_key(clip, src, tgt, steps, options, place_arms)}.pt"
        data = None
        if path.exists():
            try:
                data = torch.load(path, weights_only=True)
            except Exception:  # a corrupt or foreign file: refine again and overwrite
                data = None
        motion = Motion(root=clip.root, rotations=clip.rotations, fps=clip.fps, name=clip.motion)
        if data is None:
            out = copy.retarget(motion, src, tgt, refine=steps, refine_options=options, progress=False,
                                place_arms=place_arms)
            data = {"rotations": out.rotations.detach().float(), "root": out.root.detach().float()}
            atomic_torch_save(data, path)
        if store_base and "base_rotations" not in data:  # the placement alone: cheap, kept with the pair
            data = {**data, "base_rotations": copy.retarget(motion, src, tgt, progress=False,
                                                            place_arms=place_arms).rotations.detach().float()}
            atomic_torch_save(data, path)
        teachers[(clip.source, tname)] = ClipRecord(tname, clip.motion, data["rotations"], data["root"], clip.fps,
                                                    None, f"teacher:{clip.source}->{tname}",
                                                    data.get("base_rotations") if store_base else None)
        bar.update(1)
    bar.close()
    return MotionLibrary({}, [], name="refined_pairs", paired=False, teachers=teachers)
