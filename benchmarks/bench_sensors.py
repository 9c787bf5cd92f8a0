"""Sensor extraction benchmark: ms per character and valid sensors per association rule.

    python benchmarks/bench_sensors.py [--repeats 7] [--threads 1] [--no-rules]

For every shared Mixamo character (``../shared/data/mixamo/characters``; skipped with a message when
absent): the median wall time of :func:`meshret.sensors.extract_sensors` with the ``paper`` layout
from a loaded character, cold (embree scene, normals and rays built; no cache) and warm (scene
reused), then the valid-sensor counts (of 288) for the default association rule and the alternatives
that chose it.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("MESHRET_SHARED_DATA", ROOT.parent / "shared" / "data")) / "mixamo" / "characters"

RULES = {
    "default (chain nbrs, 0.1, limb, side, exits)": {},
    "strict: bone joints only, 0.1": dict(neighbours=False, limb_check=False, side_check=False, exits_only=False),
    "bone joints only, 0.05": dict(threshold=0.05, neighbours=False, limb_check=False, side_check=False,
                                   exits_only=False),
    "chain nbrs, 0.1, no checks": dict(limb_check=False, side_check=False, exits_only=False),
    "chain nbrs, 0.2 + checks": dict(threshold=0.2),
    "chain nbrs, 0.05 + checks": dict(threshold=0.05),
    "default but any hit (no exits_only)": dict(exits_only=False),
    "default but last exit": dict(nearest=False),
}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--no-rules", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    paths = sorted(DATA.glob("*.npz")) if DATA.exists() else []
    if not paths:
        print(f"skipped: no Mixamo characters at {DATA}")
        return 0

    import meshret
    from meshret.sensors import Association, extract_sensors
    from meshret.sensors.raycast import clear_mesh_queries, embree_available

    chars = [meshret.load_character(p) for p in paths]
    print(f"torch threads {torch.get_num_threads()}; embree: {embree_available()}; layout paper (288 sensors)")
    print(f"{'character':22s} {'V':>6s} {'F':>6s} {'cold ms':>8s} {'warm ms':>8s} {'valid':>6s}")
    colds = []
    for ch in chars:
        cold, warm = [], []
        for _ in range(args.repeats):
            clear_mesh_queries()
            t = time.perf_counter()
            s = extract_sensors(ch, cache=False)
            cold.append(time.perf_counter() - t)
            t = time.perf_counter()
            extract_sensors(ch, cache=False)
            warm.append(time.perf_counter() - t)
        colds.append(statistics.median(cold))
        print(f"{ch.name:22s} {ch.num_vertices:6d} {ch.faces.shape[0]:6d} {1e3 * statistics.median(cold):8.1f} "
              f"{1e3 * statistics.median(warm):8.1f} {s.num_valid:6d}")
    print(f"median cold extraction over characters: {1e3 * statistics.median(colds):.1f} ms "
          f"(max {1e3 * max(colds):.1f} ms)")
    if args.no_rules:
        return 0
    print("\nvalid sensors of 288 per association rule")
    short = [c.name[:8] for c in chars]
    print(f"{'rule':46s} " + " ".join(f"{n:>8s}" for n in short) + f" {'min':>5s}")
    for label, kw in RULES.items():
        counts = [extract_sensors(ch, association=Association(**kw), cache=False).num_valid for ch in chars]
        print(f"{label:46s} " + " ".join(f"{c:8d}" for c in counts) + f" {min(counts):5d}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
