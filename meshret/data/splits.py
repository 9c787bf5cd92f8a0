"""The paper's evaluation splits: characters seen/unseen × motions seen/unseen.

A split spec (from the recipe) names the unseen characters and unseen motions, either as lists of
names or as fractions drawn with a seed::

    split: {unseen_characters: 0.25, unseen_motions: [clap_02, pray_01], seed: 0}

Training uses seen characters (as source and target) and seen motions only. An evaluation pair is a
source clip of motion ``m`` performed by a seen character and a target character ``B``:
UC/SC by whether ``B`` is unseen, UM/SM by whether ``m`` is unseen.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..registry import near_misses

SPLITS = ("UC+UM", "SC+UM", "UC+SM", "SC+SM")


@dataclass
class Split:
    seen_characters: list[str]
    unseen_characters: list[str]
    seen_motions: list[str]
    unseen_motions: list[str]

    def characters(self, name: str) -> list[str]:
        return self.unseen_characters if name.startswith("UC") else self.seen_characters

    def motions(self, name: str) -> list[str]:
        return self.unseen_motions if name.endswith("UM") else self.seen_motions


def _choose(items: list[str], spec, rng, what: str) -> list[str]:
    if spec is None:
        return []
    if isinstance(spec, (int, float)) and not isinstance(spec, bool):
        if not 0 <= spec < 1:
            raise ConfigError(f"split.unseen_{what}: a fraction must lie in [0, 1), got {spec}")
        k = int(round(spec * len(items)))
        if spec > 0:
            k = max(1, min(k, len(items) - 1))
        return sorted(rng.choice(items, size=k, replace=False).tolist()) if k else []
    names = [str(s) for s in spec]
    bad = [n for n in names if n not in items]
    if bad:
        raise ConfigError(f"split.unseen_{what}: unknown {what} {bad}{near_misses(bad[0], items)} (known: {items})")
    return sorted(names)


def make_split(characters: list[str], motions: list[str], unseen_characters=0.25, unseen_motions=0.2,
               seed: int = 0) -> Split:
    """Draw (or take) the unseen sets; the rest are seen. Deterministic given ``seed``."""
    rng = np.random.default_rng(seed)
    uc = _choose(sorted(characters), unseen_characters, rng, "characters")
    um = _choose(sorted(motions), unseen_motions, rng, "motions")
    return Split([c for c in characters if c not in uc], uc, [m for m in motions if m not in um], um)
