"""A motion library: characters and the clips they perform, from the procedural cache or a real folder.

Both dataset types give the same record: a :class:`MotionLibrary` with characters by name and a list
of :class:`ClipRecord` (30 fps, canonical skeleton). A clip's ``motion`` names the motion it performs
(``clap_01`` for procedural data, the file stem for real clips); two clips with the same motion on
two characters are a ground-truth pair (procedural data has them for every pair of bodies).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import torch

from ..character import Character
from ..errors import FileFormatError
from ..registry import DATASETS


@dataclass
class ClipRecord:
    """One clip. ``rotations`` (T, 22, 6), ``root`` (T, 3) cm, at ``fps`` (30 unless stated)."""

    character: str
    motion: str
    rotations: torch.Tensor
    root: torch.Tensor
    fps: float = 30.0
    contact_frames: torch.Tensor | None = None
    source: str = ""
    #: (T, 22, 6) the pose a network that corrects a placed pose starts from (a teacher pair's Copy through
    #: the arm placement, :mod:`meshret.teacher` ``store_base``), or None: Copy (the source's rotations)
    base_rotations: torch.Tensor | None = None

    @property
    def num_frames(self) -> int:
        return int(self.rotations.shape[0])


@dataclass
class MotionLibrary:
    """Characters (by name, in a fixed order) and clips."""

    characters: dict[str, Character]
    clips: list[ClipRecord]
    name: str = "library"
    paired: bool = False  # every character performs every motion (ground truth exists for every pair)
    #: ``(source clip's source, target name) -> ClipRecord``: paired targets made by a teacher
    #: (:mod:`meshret.teacher`), for clips that have no ground truth of their own on that target.
    teachers: dict = field(default_factory=dict)
    _by_key: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        self._by_key = {(c.character, c.motion): i for i, c in enumerate(self.clips)}

    @property
    def character_names(self) -> list[str]:
        return list(self.characters)

    @property
    def motion_names(self) -> list[str]:
        return sorted({c.motion for c in self.clips})

    def find(self, character: str, motion: str) -> ClipRecord | None:
        i = self._by_key.get((character, motion))
        return None if i is None else self.clips[i]

    def target_of(self, clip: ClipRecord, character: str) -> ClipRecord | None:
        """The motion of ``clip`` on ``character``: a teacher's pair first, else the ground truth (the same
        motion performed by ``character``), else None."""
        return self.teachers.get((clip.source, character)) or self.find(character, clip.motion)

    @property
    def has_bases(self) -> bool:
        """Whether teacher pairs keep a placed base pose (``base_rotations``): items then carry ``q_base``."""
        return any(t.base_rotations is not None for t in self.teachers.values())

    def teacher_targets(self, clip: ClipRecord) -> list[str]:
        """Names of the characters a teacher pair exists for with ``clip`` as the source."""
        return [t for (s, t) in self.teachers if s == clip.source]


@DATASETS.register("procedural")
def procedural(n_characters: int = 24, variations: int = 3, actions=None, seed: int = 0, resolution=None,
               root: str | None = None, workers: int | None = None, progress: bool = True) -> MotionLibrary:
    """The embedded default: built on first use into the cache (see :mod:`meshret.procedural.build`)."""
    from ..procedural.actions import ACTIONS
    from ..procedural.build import (ProceduralConfig, build_procedural, load_index, load_procedural_character,
                                   load_procedural_clips)

    cfg = ProceduralConfig(n_characters=n_characters, variations=variations, actions=list(actions or ACTIONS),
                           seed=seed, resolution=resolution)
    folder = build_procedural(cfg, Path(root) if root else None, workers=workers, progress=progress)
    index = load_index(folder)
    characters, clips = {}, []
    for entry in index["characters"]:
        name = entry["name"]
        characters[name] = load_procedural_character(folder, name)
        data = load_procedural_clips(folder, name)
        for c in data["clips"]:
            clips.append(ClipRecord(name, c["motion"], c["rotations"], c["root"], data["fps"], c["contact_frames"],
                                    source=f"{folder.name}/{name}/{c['motion']}"))
    return MotionLibrary(characters, clips, name="procedural", paired=True)


@DATASETS.register("mixamo_folder")
def mixamo_folder(root: str, characters: list[str] | None = None, fps: float = 30.0, max_frames: int | None = None,
                  align_rest: bool = True) -> MotionLibrary:
    """A real folder laid out as ``../shared/data/mixamo``: ``characters/*.npz|glb|fbx`` and
    ``motions/<Character>/*.bvh`` (clips grouped by their performing character).

    Clips are resampled to ``fps``; with ``align_rest`` a clip whose BVH rest pose differs from its
    performer's mesh bind pose is re-expressed relative to the bind pose (see :mod:`meshret.io.rest_align`).
    """
    from ..io import load_character, load_motion

    root_p = Path(root)
    cdir, mdir = root_p / "characters", root_p / "motions"
    if not cdir.is_dir():
        raise FileFormatError(root_p, "expected a 'characters' folder (characters/*.npz|glb|fbx) and 'motions/<Character>/*.bvh'")
    files = sorted(p for p in cdir.iterdir() if p.suffix.lower() in (".npz", ".glb", ".gltf", ".fbx"))
    if characters:
        wanted = set(characters)
        missing = wanted - {p.stem for p in files}
        if missing:
            raise FileFormatError(cdir, f"characters {sorted(missing)} not found; found {[p.stem for p in files]}")
        files = [p for p in files if p.stem in wanted]
    chars = {p.stem: load_character(p) for p in files}
    clips = []
    if mdir.is_dir():
        for performer in sorted(d for d in mdir.iterdir() if d.is_dir()):
            if performer.name not in chars:
                continue
            for f in sorted(performer.glob("*.bvh")):
                m = load_motion(f)
                if align_rest:
                    from ..io.rest_align import align_to_character

                    m = align_to_character(m, chars[performer.name])
                m = m.resample(fps)
                if max_frames:
                    m = m.slice(0, max_frames)
                clips.append(ClipRecord(performer.name, f.stem, m.rotations, m.root, fps, None, str(f)))
    return MotionLibrary(chars, clips, name=f"mixamo_folder:{root_p.name}", paired=False)


def put_on_performer(motion, performer: Character, fps: float = 30.0, max_frames: int | None = None):
    """A clip without a mesh of its own put on ``performer`` the way Copy would, as a
    :class:`~meshret.motion.Motion` at ``fps`` (its first ``max_frames`` frames where given): its local
    rotations re-expressed against the performer's bind pose (:func:`meshret.io.rest_align.align_to_character`)
    and its root trajectory (T, 3) scaled by the performer's rest hip height over the clip's median hip
    height (cm), so the feet stay on the ground."""
    from ..io.rest_align import align_to_character
    from ..motion import Motion

    m = align_to_character(motion, performer).resample(fps)
    if max_frames:
        m = m.slice(0, max_frames)
    rest_hip = float(performer.rest_joints[0, 1] - performer.rest_joints[:, 1].min())
    root = m.root * (rest_hip / float(m.root[:, 1].median().clamp(min=1.0)))
    return Motion(root, m.rotations, m.fps, list(m.joint_names), name=m.name, source=m.source)


@DATASETS.register("bvh_clips")
def bvh_clips(root: str, performers: list[str], characters: dict[str, Character], fps: float = 30.0,
              pattern: str = "*.bvh", max_clips: int | None = None, max_frames: int | None = None,
              seed: int = 0) -> MotionLibrary:
    """Unpaired real clips without a mesh of their own (e.g. the Bandai or CMU BVH), each assigned to a
    performer drawn (seeded) from ``performers``, characters of the datasets listed before it in a
    ``combined`` node.

    A clip is put on its performer the way Copy would: its local rotations re-expressed against the
    performer's bind pose (:func:`meshret.io.rest_align.align_to_character`) and its root trajectory
    scaled by the performer's rest hip height over the clip's median hip height, so the feet stay on the
    ground. The clip's own interpenetration on that body is kept, as a real noisy source.
    """
    import numpy as np

    from ..io import load_motion

    missing = [p for p in performers if p not in characters]
    if missing:
        raise FileFormatError(Path(root), f"bvh_clips performers {missing} are not characters of the datasets "
                                          f"listed before it ({sorted(characters)})")
    files = sorted(Path(root).glob(pattern))
    if not files:
        raise FileFormatError(Path(root), f"no clips matching {pattern!r}")
    rng = np.random.default_rng(seed)
    if max_clips:
        files = [files[i] for i in sorted(rng.choice(len(files), size=min(max_clips, len(files)), replace=False))]
    import warnings

    from ..joint_map import JointMapWarning

    clips = []
    for f in files:
        name = performers[int(rng.integers(len(performers)))]
        perf = characters[name]
        with warnings.catch_warnings():  # one rig, one warning: not one per clip
            if clips:
                warnings.simplefilter("ignore", JointMapWarning)
            m = put_on_performer(load_motion(f), perf, fps, max_frames)
        clips.append(ClipRecord(name, f.stem, m.rotations, m.root, fps, None, str(f)))
    return MotionLibrary({}, clips, name=f"bvh_clips:{Path(root).name}", paired=False)


@DATASETS.register("reshaped")
def reshaped(of: list[str], characters: dict[str, Character], variants: int = 2, seed: int = 0,
             ranges: dict | None = None) -> MotionLibrary:
    """New bodies without clips of their own: each character named in ``of`` (characters of the datasets
    listed before it in a ``combined`` node) reshaped ``variants`` times about its bones
    (:func:`meshret.data.reshape.reshape_character`, factors drawn seeded within ``ranges``, the keyword
    ranges of :func:`meshret.data.reshape.draw_shapes`), named ``<name>~<k>``. They are training targets
    only (no clip is performed by them); keep held-out characters out of ``of``.
    """
    from ..errors import ConfigError
    from .reshape import draw_shapes, reshape_character

    missing = [n for n in of if n not in characters]
    if missing:
        raise ConfigError(f"reshaped.of: characters {missing} are not characters of the datasets listed before "
                          f"it ({sorted(characters)})")
    try:
        shapes = draw_shapes(len(of) * int(variants), int(seed), **dict(ranges or {}))
    except TypeError as exc:
        raise ConfigError(f"reshaped.ranges: {exc}") from exc
    out = {}
    for i, name in enumerate(of):
        for k in range(int(variants)):
            new = f"{name}~{k}"
            out[new] = reshape_character(characters[name], shapes[i * int(variants) + k], new)
    return MotionLibrary(out, [], name="reshaped", paired=False)


@DATASETS.register("combined")
def combined(parts: list) -> MotionLibrary:
    """Several datasets as one library: characters and clips of every part, in order.

    Names must be unique across parts. A ``bvh_clips`` part takes its performers from the characters of
    the parts before it; a ``refined_pairs`` part (:mod:`meshret.teacher`) the library of the parts before
    it, whose clips it pairs with refined targets. Ground truth exists only within a paired part (procedural data); across parts
    there is none, so the library is unpaired unless every part is.
    """
    from ..errors import ConfigError

    characters: dict[str, Character] = {}
    clips: list[ClipRecord] = []
    teachers: dict = {}
    paired = True
    for i, node in enumerate(parts):
        node = dict(node)
        extra = {}
        if node.get("type") in ("bvh_clips", "reshaped"):
            extra = {"characters": dict(characters)}
        elif node.get("type") == "refined_pairs":
            extra = {"library": MotionLibrary(dict(characters), list(clips))}
        lib = DATASETS.build(node, path=f"data.dataset.parts[{i}]", **extra)
        teachers.update(lib.teachers)
        if node.get("type") == "refined_pairs":
            continue
        clash = sorted(set(lib.characters) & set(characters))
        if clash:
            raise ConfigError(f"data.dataset.parts[{i}]: characters {clash} already come from an earlier part")
        characters.update(lib.characters)
        clips.extend(lib.clips)
        paired = paired and lib.paired
    return MotionLibrary(characters, clips, name="combined", paired=paired, teachers=teachers)
