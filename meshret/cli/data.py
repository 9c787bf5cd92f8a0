"""``meshret data make`` (build the embedded default dataset), ``meshret data show`` (contact sheet) and
``meshret data clean`` (remove the folders an older generator left in the cache, and the sensor cache's
files of an older version)."""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path


DEFAULT_BODIES, DEFAULT_VARIATIONS = 24, 3
#: Seconds the default dataset (24 bodies x 3 variations) took to build on the README's 2-core CPU.
DEFAULT_BUILD_S = 340.0


def add_arguments(p) -> None:
    sub = p.add_subparsers(dest="data_command", metavar="ACTION", required=True)
    make = sub.add_parser("make", help="build the procedural dataset into the cache (reused when present; an "
                                             "interrupted build resumes with the bodies it had not finished)")
    _common(make)
    make.add_argument("--force", action="store_true", help="rebuild every body even if the cache (or part of it) exists")
    show = sub.add_parser("show", help="render a contact sheet PNG of the generated characters and one action")
    _common(show)
    show.add_argument("--out", default="data_contact_sheet.png",
                      help="output PNG (default: data_contact_sheet.png in the working folder)")
    show.add_argument("--action", default="clap", help="the action shown on three bodies")
    clean = sub.add_parser("clean", help="list the dataset folders an older generator version left in the cache "
                                         "and the sensor cache's files of an older version (--yes removes them)")
    clean.add_argument("--root", default=None, help="dataset cache folder (default $MESHRET_DATA or ~/.cache/meshret/data; "
                                                    "the sensor cache is $MESHRET_CACHE or ~/.cache/meshret/sensors)")
    clean.add_argument("--yes", action="store_true", help="remove the stale dataset folders and sensor-cache files "
                                                          "(without it they are only listed)")
    clean.add_argument("--sensors", action="store_true",
                       help="with --yes, remove every sensor set and body distance grid of the sensor cache, current "
                            "ones too (each is recomputed from its character on next use, a few seconds per "
                            "character); other files and subfolders are kept")


def _common(p) -> None:
    p.add_argument("--characters", type=int, default=None,
                   help=f"number of procedural bodies (make: default {DEFAULT_BODIES}; show: the dataset already built)")
    p.add_argument("--variations", type=int, default=None,
                   help=f"variations of every action (make: default {DEFAULT_VARIATIONS}; show: the dataset already built)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--root", default=None, help="cache folder (default $MESHRET_DATA or ~/.cache/meshret/data)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: the CPU count, at most 4)")
    p.add_argument("--tiny", action="store_true", help="4 bodies x 1 variation: a few seconds, for tests")


def _config(args):
    from ..procedural.build import ProceduralConfig

    if args.tiny:
        return ProceduralConfig(n_characters=4, variations=1, seed=args.seed)
    return ProceduralConfig(n_characters=args.characters or DEFAULT_BODIES,
                            variations=args.variations or DEFAULT_VARIATIONS, seed=args.seed)


def _quickstart_config(seed: int):
    """The dataset ``meshret fit recipe=quickstart`` builds (and caches)."""
    from ..config import load_recipe
    from ..procedural.build import ProceduralConfig

    node = load_recipe("quickstart", [])["data"]["dataset"]
    return ProceduralConfig(n_characters=int(node["n_characters"]), variations=int(node["variations"]),
                            seed=int(node.get("seed", seed)))


def _show_folder(args, root: Path):
    """(folder, built now): the newest dataset already in ``root``, or else the quickstart one, built."""
    from ..procedural.build import build_procedural

    if args.tiny or args.characters is not None or args.variations is not None:
        return build_procedural(_config(args), root, workers=args.workers), True
    built = sorted(root.glob("*/index.json"), key=lambda p: p.stat().st_mtime)
    if built:
        return built[-1].parent, False
    cfg = _quickstart_config(args.seed)
    est = DEFAULT_BUILD_S * cfg.n_characters * cfg.variations / (DEFAULT_BODIES * DEFAULT_VARIATIONS)
    print(f"no dataset in {root} yet: building the one recipe=quickstart uses ({cfg.n_characters} bodies x "
          f"{cfg.variations} variations; about {est / 60:.0f} min on a free 2-core CPU, once) ...", flush=True)
    return build_procedural(cfg, root, workers=args.workers), True


def _megabytes(n: int) -> str:
    return f"{n / 2**20:,.0f} MB"


def _describe(d) -> str:
    """One cached folder (a :class:`~meshret.procedural.stale.CachedDataset`): its settings, generator
    version and size."""
    cfg = d.config
    known = {"n_characters", "variations"} <= cfg.keys()
    shape = f"{cfg['n_characters']} bodies x {cfg['variations']} variations, " if known else ""
    done = "" if d.finished else ", unfinished"
    return f"{d.path.name} ({shape}generator {d.version or 'unknown'}{done}, {_megabytes(d.size)})"


def clean(root: Path, remove: bool, every_sensor_file: bool = False) -> int:
    """``meshret data clean``: list (and with ``remove`` delete) the stale dataset folders under ``root``,
    then the sensor cache's stale files (with ``every_sensor_file``: all its sensor sets and grids)."""
    from ..errors import InvalidValueError
    from ..sensors.scs import cache_dir

    sensor_folder = cache_dir()
    if root.exists() and not root.is_dir():
        raise InvalidValueError(f"--root: {root} is a file, expected the cache folder")
    if sensor_folder.exists() and not sensor_folder.is_dir():  # checked before anything is removed
        raise InvalidValueError(f"sensor cache: {sensor_folder} ($MESHRET_CACHE or ~/.cache/meshret/sensors) "
                                "is a file, expected a folder")
    _clean_datasets(root, remove)
    _clean_sensor_cache(sensor_folder, remove, every_sensor_file)
    return 0


def _clean_datasets(root: Path, remove: bool) -> None:
    import shutil

    from ..procedural.build import GENERATOR_VERSION
    from ..procedural.stale import cached_datasets

    found = cached_datasets(root)
    stale = [d for d in found if d.status == "stale"]
    kept = [d for d in found if d.status != "stale"]
    freed = sum(d.size for d in stale)
    if not stale:
        print(f"meshret data clean: no stale dataset folders in {root} (generator {GENERATOR_VERSION}; "
              f"{len(kept)} kept, {_megabytes(sum(d.size for d in kept))})")
        return
    print(f"meshret data clean: {len(stale)} dataset folders in {root} were built by another generator version "
          f"than this one's ({GENERATOR_VERSION}), {_megabytes(freed)}:")
    for d in stale:
        print(f"  {_describe(d)}")
    for d in kept:
        why = "current" if d.status == "current" else "kept: its generator version is not recorded"
        print(f"  kept ({why}): {_describe(d)}")
    if not remove:
        print("nothing removed; `meshret data clean --yes` removes the folders listed above as built by another version")
        return
    for d in stale:
        shutil.rmtree(d.path)
    print(f"removed {len(stale)} folders, {_megabytes(freed)} freed")


def _clean_sensor_cache(folder: Path, remove: bool, every: bool) -> None:
    """The summary line of the sensor cache, then what was (or would be) removed: its stale files, or with
    ``every`` all its sensor sets and grids; foreign files are never touched."""
    from ..body_sdf import VERSION as GRID_VERSION
    from ..sensor_cache import cached_sensor_files
    from ..sensors.scs import VERSION as SENSOR_VERSION

    listed = cached_sensor_files(folder)
    found = [f for f in listed if f.status != "foreign"]
    stale = [f for f in found if f.status == "stale"]
    n_sets = sum(f.kind == "sensors" for f in found)
    foreign = f"; {len(listed) - len(found)} other .pt files left alone" if len(listed) > len(found) else ""
    print(f"sensor cache {folder}: {len(found)} files, {_megabytes(sum(f.size for f in found))} ({n_sets} sensor "
          f"sets, {len(found) - n_sets} body distance grids); {len(stale)} stale, {_megabytes(sum(f.size for f in stale))} "
          f"(named with another version than sensors {SENSOR_VERSION}, grids {GRID_VERSION}){foreign}")
    doomed, what = (found, "sensor-cache files") if every else (stale, "stale sensor-cache files")
    if not doomed:
        return
    freed = _megabytes(sum(f.size for f in doomed))
    again = " (each is recomputed from its character on next use, a few seconds per character)" if every else ""
    if not remove:
        flags = "--sensors --yes" if every else "--yes"
        print(f"nothing removed there; `meshret data clean {flags}` removes the {len(doomed)} {what}, {freed}{again}")
        return
    for f in doomed:
        f.path.unlink(missing_ok=True)
    print(f"removed {len(doomed)} {what}, {freed} freed{again}")


def run(args) -> int:
    from ..procedural.build import build_procedural, data_root, load_index

    t0 = time.time()
    root = Path(args.root) if args.root else data_root()
    if args.data_command == "clean":
        return clean(root, args.yes, args.sensors)
    if args.data_command == "show":
        from .common import check_output

        out = check_output(args.out, (".png",))  # before any work
        folder, _ = _show_folder(args, root)
        index = load_index(folder)
        cfg = index["config"]
        print(f"dataset: {folder} ({cfg['n_characters']} bodies x {cfg['variations']} variations)", flush=True)
        from ..render.dataset import contact_sheet

        out = contact_sheet(folder, out, action=args.action)
        print(f"wrote {out} in {time.time() - t0:.1f} s")
        return 0
    cfg = _config(args)
    folder = build_procedural(cfg, root, workers=args.workers, force=getattr(args, "force", False))
    index = load_index(folder)
    n_clips = sum(c["clips"] for c in index["characters"])
    reasons = Counter(d["reason"] for c in index["characters"] for d in c["dropped"])
    left_out = ", ".join(f"{n} {r}" for r, n in sorted(reasons.items())) or "none"
    heights = [c["height"] for c in index["characters"]]
    n_resumed = index.get("resumed_bodies", 0)  # absent in an index built before resuming existed
    resumed = f" ({n_resumed} bodies built by an earlier, interrupted call)" if n_resumed else ""
    print(f"dataset: {folder}")
    print(f"{len(index['characters'])} bodies ({min(heights):.0f}-{max(heights):.0f} cm), {n_clips} clips at "
          f"{cfg.fps:g} fps; (body, clip) pairs left out: {left_out}; "
          f"built in {index['build_seconds']} s{resumed}, this call took {time.time() - t0:.1f} s")
    return 0
