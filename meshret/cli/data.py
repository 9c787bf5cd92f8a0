"""``meshret data make`` (build the embedded default dataset) and ``meshret data show`` (contact sheet)."""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path


def add_arguments(p) -> None:
    sub = p.add_subparsers(dest="data_command", metavar="ACTION", required=True)
    make = sub.add_parser("make", help="build the procedural dataset into the cache (reused when present)")
    _common(make)
    make.add_argument("--force", action="store_true", help="rebuild even if the cache exists")
    show = sub.add_parser("show", help="render a contact sheet PNG of the generated characters and one action")
    _common(show)
    show.add_argument("--out", default="docs/data_contact_sheet.png", help="output PNG")
    show.add_argument("--action", default="clap", help="the action shown on three bodies")


def _common(p) -> None:
    p.add_argument("--characters", type=int, default=24, help="number of procedural bodies (default 24)")
    p.add_argument("--variations", type=int, default=3, help="variations of every action (default 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--root", default=None, help="cache folder (default $MESHRET_DATA or ~/.cache/meshret/data)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: the CPU count, at most 4)")
    p.add_argument("--tiny", action="store_true", help="4 bodies x 1 variation: a few seconds, for tests")


def _config(args):
    from ..data.procedural import ProceduralConfig

    if args.tiny:
        return ProceduralConfig(n_characters=4, variations=1, seed=args.seed)
    return ProceduralConfig(n_characters=args.characters, variations=args.variations, seed=args.seed)


def run(args) -> int:
    from ..data.procedural import build_procedural, load_index

    cfg = _config(args)
    t0 = time.time()
    folder = build_procedural(cfg, Path(args.root) if args.root else None, workers=args.workers,
                              force=getattr(args, "force", False))
    index = load_index(folder)
    if args.data_command == "make":
        n_clips = sum(c["clips"] for c in index["characters"])
        reasons = Counter(d["reason"] for c in index["characters"] for d in c["dropped"])
        left_out = ", ".join(f"{n} {r}" for r, n in sorted(reasons.items())) or "none"
        heights = [c["height"] for c in index["characters"]]
        print(f"dataset: {folder}")
        print(f"{len(index['characters'])} bodies ({min(heights):.0f}-{max(heights):.0f} cm), {n_clips} clips at "
              f"{cfg.fps:g} fps; (body, clip) pairs left out: {left_out}; "
              f"built in {index['build_seconds']} s, this call took {time.time() - t0:.1f} s")
        return 0
    from ..render.dataset import contact_sheet

    out = contact_sheet(folder, args.out, action=args.action)
    print(f"wrote {out}")
    return 0
