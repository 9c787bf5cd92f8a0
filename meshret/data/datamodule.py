"""The LightningDataModule: random windows of source motion with a target body, per the paper.

Training items: a random seen clip, a random window of ``window`` frames (30 at 30 fps), and a target
character that is the source itself with probability ``p_same`` (0.5 in the paper) and otherwise a
random other seen character. Validation items are fixed (seeded) windows per evaluation split with the
ground-truth target motion where the library has it. Items carry character *indices*; the geometry
(sensors, skeletons) is in the :class:`~meshret.bank.CharacterBank`.
"""

from __future__ import annotations

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from ..bank import CharacterBank
from ..registry import DATASETS
from .library import MotionLibrary
from .splits import SPLITS, Split, make_split


def _window(clip, start: int, T: int):
    """(T, 22, 6), (T, 3) from ``start``, padding short clips by holding the last frame."""
    n = clip.num_frames
    idx = torch.arange(start, start + T).clamp(max=n - 1)
    return clip.rotations[idx], clip.root[idx]


def _item(lib, names, clip, start: int, T: int, src: int, tgt: int) -> dict:
    """One item: the source window, and the same window of the motion on the target when it exists.

    Where the library's teacher pairs keep a placed base pose (``lib.has_bases``) every item also has
    ``q_base`` (T, 22, 6): the pair's placed pose where the target is a teacher's, else the source's
    rotations (Copy), and ``has_base``."""
    q, root = _window(clip, start, T)
    item = {"src": src, "tgt": tgt, "q_src": q, "root_src": root}
    gt = clip if tgt == src else lib.target_of(clip, names[tgt])
    if gt is not None and gt.num_frames == clip.num_frames:
        item["q_gt"], item["root_gt"] = _window(gt, start, T)
        item["has_gt"] = True
    else:
        item["q_gt"], item["root_gt"], item["has_gt"] = q, root, False
    if lib.has_bases:
        base = gt.base_rotations if tgt != src and item["has_gt"] else None
        item["q_base"] = base[torch.arange(start, start + T).clamp(max=base.shape[0] - 1)] if base is not None else q
        item["has_base"] = base is not None
    return item


class TrainWindows(Dataset):
    """Random windows; ``length`` items per epoch (sampling with replacement).

    Item ``k`` is window ``k % length`` of epoch ``k // length``: the epoch travels in the index (from
    :class:`EpochWindowSampler`), so each epoch draws new windows, a resumed run draws the same ones as
    an uninterrupted run, and DataLoader workers need no shared state.
    """

    def __init__(self, library: MotionLibrary, clips: list[int], targets: list[str], names: list[str], window: int,
                 p_same: float, length: int, seed: int, p_teacher: float = 0.0, p_taught_clip: float = 0.0):
        self.lib, self.clips, self.window, self.p_same, self.length, self.seed = library, clips, window, p_same, length, seed
        self.names, self.p_teacher, self.p_taught_clip = names, float(p_teacher), float(p_taught_clip)
        self.targets = [names.index(t) for t in targets]
        seen = set(targets)
        self.teacher_targets = {ci: [names.index(t) for t in library.teacher_targets(library.clips[ci]) if t in seen]
                                for ci in set(clips)} if library.teachers else {}
        self.taught_clips = sorted(ci for ci, t in self.teacher_targets.items() if t)

    def __len__(self):
        return self.length

    def __getitem__(self, k):
        epoch, i = divmod(int(k), self.length)
        rng = np.random.default_rng([self.seed, epoch, i])
        if self.p_taught_clip and self.taught_clips and rng.random() < self.p_taught_clip:
            ci = self.taught_clips[rng.integers(len(self.taught_clips))]  # a clip with teacher pairs
        else:
            ci = self.clips[rng.integers(len(self.clips))]
        clip = self.lib.clips[ci]
        start = int(rng.integers(0, max(1, clip.num_frames - self.window + 1)))
        src = self.names.index(clip.character)
        others = [t for t in self.targets if t != src]
        taught = self.teacher_targets.get(ci)
        if taught and rng.random() < self.p_teacher:  # a target whose refined motion is the item's truth
            tgt = int(taught[rng.integers(len(taught))])
        else:
            tgt = src if (rng.random() < self.p_same or not others) else int(others[rng.integers(len(others))])
        return _item(self.lib, self.names, clip, start, self.window, src, tgt)


class EpochWindowSampler(Sampler[int]):
    """Indices ``epoch · length + i`` of this process's share of an epoch's ``length`` windows.

    Lightning calls :meth:`set_epoch` before every training epoch (also after a resume, with the
    restored epoch). Under a distributed strategy rank ``r`` of ``w`` takes ``i = r, r + w, ...``, so
    the ranks see different windows and together the same ones a single process sees; ``rank`` and
    ``world`` default to the initialised process group's.
    """

    def __init__(self, length: int, rank: int | None = None, world: int | None = None):
        self.length, self.epoch = int(length), 0
        self._rank, self._world = rank, world

    def _shard(self) -> tuple[int, int]:
        import torch.distributed as dist

        if self._rank is not None:
            return self._rank, self._world or 1
        if dist.is_available() and dist.is_initialized():
            return dist.get_rank(), dist.get_world_size()
        return 0, 1

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __iter__(self):
        rank, world = self._shard()
        base = self.epoch * self.length
        return iter(range(base + rank, base + self.length, world))

    def __len__(self):
        rank, world = self._shard()
        return len(range(rank, self.length, world))


class EvalWindows(Dataset):
    """Fixed evaluation items: (source clip, window start, target) with ground truth where it exists."""

    def __init__(self, library: MotionLibrary, items: list[tuple[int, int, int]], names: list[str], window: int):
        self.lib, self.items, self.names, self.window = library, items, names, window

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        ci, start, tgt = self.items[i]
        clip = self.lib.clips[ci]
        item = _item(self.lib, self.names, clip, start, self.window, self.names.index(clip.character), tgt)
        item.update(clip=ci, start=start)
        return item


def eval_items(library: MotionLibrary, split: Split, name: str, per_split: int, window: int, seed: int):
    """Seeded evaluation items of one split: source clips by seen performers, targets from the split."""
    rng = np.random.default_rng([seed, SPLITS.index(name)])
    motions = set(split.motions(name))
    sources = [i for i, c in enumerate(library.clips) if c.motion in motions and c.character in split.seen_characters]
    targets = split.characters(name)
    names = library.character_names
    pool = []
    for ci in sources:
        c = library.clips[ci]
        for t in targets:
            if t == c.character:
                continue
            pool.append((ci, names.index(t)))
    if not pool:
        return []
    pick = rng.choice(len(pool), size=min(per_split, len(pool)), replace=False)
    out = []
    for k in sorted(pick.tolist()):
        ci, t = pool[k]
        n = library.clips[ci].num_frames
        start = max(0, (n - window) // 2)  # the middle of the clip: where the contacts are held
        out.append((ci, start, t))
    return out


class RetargetDataModule(L.LightningDataModule):
    """Data for training and evaluating a retargeter.

    Args:
        dataset: a dataset node ``{type: procedural | mixamo_folder, ...}`` (registry ``DATASETS``).
        split: ``{unseen_characters, unseen_motions, seed}`` (see :mod:`meshret.data.splits`).
        window: frames per item (30 at 30 fps in the paper).
        batch_size, num_workers: loader settings.
        p_same: probability that the target is the source character.
        p_teacher: probability that a clip with teacher pairs (:mod:`meshret.teacher`) takes one of their
            targets (the refined motion is then the item's ground truth).
        p_taught_clip: probability that a training item draws its clip from those with teacher pairs (else
            from all seen clips, as with 0): teacher pairs are a few per cent of the clips.
        epoch_length: training items per epoch.
        val_per_split: evaluation items per split.
        layout: the sensor layout node the bank is built with.
    """

    def __init__(self, dataset, split=None, window: int = 30, batch_size: int = 32, num_workers: int = 0,
                 p_same: float = 0.5, epoch_length: int = 2048, val_per_split: int = 16, layout="paper", seed: int = 0,
                 p_teacher: float = 0.0, p_taught_clip: float = 0.0):
        super().__init__()
        self.dataset_node = dataset
        self.split_spec = dict(split or {})
        self.window, self.batch_size, self.num_workers = window, batch_size, num_workers
        self.p_same, self.epoch_length, self.val_per_split, self.layout, self.seed = p_same, epoch_length, val_per_split, layout, seed
        self.p_teacher, self.p_taught_clip = p_teacher, p_taught_clip
        self.library: MotionLibrary | None = None
        self.bank: CharacterBank | None = None
        self.split: Split | None = None

    def prepare_data(self) -> None:
        pass  # building happens in setup (it is cached on disk, so every process can call it)

    def setup(self, stage=None) -> None:
        if self.library is not None:
            return
        self.library = DATASETS.build(self.dataset_node, path="data.dataset")
        self.split = make_split(self.library.character_names, self.library.motion_names, **self.split_spec)
        self.bank = CharacterBank.from_characters(self.library.characters.values(), self.layout)
        names = self.library.character_names
        train_clips = [i for i, c in enumerate(self.library.clips)
                       if c.character in self.split.seen_characters and c.motion in self.split.seen_motions]
        if not train_clips:
            from ..errors import ConfigError

            raise ConfigError("data.split: no training clips left (all characters or motions are unseen)")
        self.train_set = TrainWindows(self.library, train_clips, self.split.seen_characters, names, self.window,
                                      self.p_same, self.epoch_length, self.seed, self.p_teacher, self.p_taught_clip)
        self.val_sets = {s: EvalWindows(self.library, eval_items(self.library, self.split, s, self.val_per_split,
                                                                 self.window, self.seed), names, self.window)
                         for s in SPLITS}

    def _loader(self, ds, sampler=None):
        return DataLoader(ds, batch_size=self.batch_size, sampler=sampler, num_workers=self.num_workers,
                          persistent_workers=self.num_workers > 0, collate_fn=collate)

    def train_dataloader(self):
        return self._loader(self.train_set, EpochWindowSampler(len(self.train_set)))

    def val_dataloader(self):
        """Every process evaluates every item (the sets are small): validation metrics of a distributed
        run equal a single process's on the same items."""
        return [self._loader(ds) for s, ds in self.val_sets.items() if len(ds)]

    def val_split_names(self) -> list[str]:
        return [s for s, ds in self.val_sets.items() if len(ds)]


def collate(items):
    out = {}
    for k in items[0]:
        vals = [it[k] for it in items]
        out[k] = torch.stack(vals) if isinstance(vals[0], torch.Tensor) else torch.tensor(vals)
    return out
