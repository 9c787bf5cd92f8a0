"""``meshret sweep SWEEP.yaml [--dry-run] [--count N] [--seed S] [key=value ...]``: run a sweep locally.

The sweep file is in W&B's sweep format (``method: grid|random``, ``metric``, ``parameters`` naming
recipe keys, ``command: [meshret, fit, ${args_no_hyphens}]``); see :mod:`meshret.sweep`. Every point
runs as its own process, one after the other (``--jobs N``: N at a time), with ``logger.type=wandb +logger.group=<sweep name>
+logger.name=<point name>`` and the ``key=value`` overrides given here appended, offline
(``WANDB_MODE=offline`` unless set). A summary table sorted by the metric's goal ends the output; a
failed point shows ``failed (exit N)`` and makes the exit status 1. ``--dry-run`` prints each point's
command (shell-quoted, one a line) without running anything.
"""

from __future__ import annotations


import argparse


def _options(p, default=None) -> None:
    d = (lambda v: argparse.SUPPRESS) if default is argparse.SUPPRESS else (lambda v: v)
    p.add_argument("--dry-run", action="store_true", default=d(False),
                   help="print the commands, one a line, without running them")
    p.add_argument("--count", type=int, default=d(None),
                   help="number of points (random: instead of run_cap; grid: the first N)")
    p.add_argument("--seed", type=int, default=d(0), help="seed of a random sweep's draws (default 0)")
    p.add_argument("--no-validate", action="store_true", default=d(False),
                   help="do not load each point's recipe before running (meshret fit commands only)")
    p.add_argument("--summary-json", metavar="PATH", default=d(None), help="also write the summary as JSON to PATH")
    p.add_argument("--jobs", type=int, default=d(1), metavar="N",
                   help="run N points at a time (default 1; each point is its own process: give each "
                        "threads=1 or fewer cores' worth of threads)")


def add_arguments(p) -> None:
    p.add_argument("sweep", metavar="SWEEP.yaml", help="a W&B-format sweep file (or the name of one in sweeps/)")
    _options(p)
    # REMAINDER: options may come after the overrides too (meshret sweep F.yaml a=b --dry-run c=d)
    p.add_argument("overrides", nargs=argparse.REMAINDER, metavar="key=value",
                   help="recipe overrides appended to every point")


def parse_rest(args) -> argparse.Namespace:
    """Options mixed into the overrides are picked out of them."""
    p = argparse.ArgumentParser(prog="meshret sweep", add_help=False)
    _options(p, argparse.SUPPRESS)
    found, rest = p.parse_known_args(list(args.overrides or []))
    for k, v in vars(found).items():
        setattr(args, k, v)
    bad = [r for r in rest if r.startswith("--")]
    if bad:
        from ..errors import ConfigError

        raise ConfigError(f"unknown option {bad[0]} (options: --dry-run, --count N, --seed S, --no-validate, "
                          "--summary-json PATH, --jobs N)")
    args.overrides = rest
    if args.jobs < 1:
        from ..errors import ConfigError

        raise ConfigError(f"--jobs: expected a whole number of points at a time >= 1, got {args.jobs}")
    return args


def run(args) -> int:
    from ..sweep import load_sweep, run_sweep

    args = parse_rest(args)
    sweep = load_sweep(args.sweep)
    results = run_sweep(sweep, extra=args.overrides, count=args.count, seed=args.seed, dry_run=args.dry_run,
                        validate=not args.no_validate, summary_json=args.summary_json, jobs=args.jobs)
    return 1 if any(r.returncode != 0 for r in results) else 0
