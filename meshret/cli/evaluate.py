"""``meshret evaluate --ckpt CKPT [--ckpt CKPT2 ...] [--name NAME ...] [--refine N] [--out DIR] recipe=NAME key=value ...``

Evaluates Source, Copy and every checkpoint (and ``NAME+refineN`` rows with ``--refine``) on the
recipe's four evaluation splits and their average (:mod:`meshret.evaluate`), prints the table and
writes ``<out>/evaluation.json`` and ``<out>/evaluation.md``.

The recipe is the one stored in the (first) checkpoint, with the ``key=value`` overrides on top
(for example a bigger ``data.val_per_split``); ``recipe=NAME`` picks another one. ``--ckpt none``
evaluates Source and Copy only (plus ``Copy+refineN`` with ``--refine``) and needs ``recipe=NAME``.
The default output folder is the checkpoint's run folder with one checkpoint, else ``./evaluation``.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from ..errors import CheckpointError, ConfigError, FileFormatError


def add_arguments(p) -> None:
    p.add_argument("--ckpt", action="append", required=True, metavar="CKPT",
                   help="a checkpoint from meshret fit (repeat for several), or 'none' for Source/Copy only")
    p.add_argument("--name", action="append", metavar="NAME",
                   help="the row name of each checkpoint, in order (default: MeshRet; with several checkpoints "
                        "their recipe names)")
    p.add_argument("--refine", type=int, default=0, metavar="N",
                   help="also evaluate every model (and Copy, with --ckpt none) after N test-time refinement steps")
    p.add_argument("--out", metavar="DIR", help="output folder (default: the checkpoint's run folder, or ./evaluation)")
    p.add_argument("--max-items", type=int, default=None, metavar="N",
                   help="at most N (source clip, target) pairs per split (default: the recipe's data.val_per_split)")
    p.add_argument("--penetration-stride", type=int, default=2, metavar="K",
                   help="penetration on every K-th frame (default 2)")
    p.add_argument("--metrics-layout", default="paper", metavar="LAYOUT",
                   help="sensor layout of the contact error, the same for every row (default paper)")
    p.add_argument("--plot", metavar="PNG", help="the figure of the table (default: <out>/evaluation.png)")
    p.add_argument("overrides", nargs="*", metavar="key=value", help="recipe=NAME and recipe overrides")


def _split(items) -> tuple[str | None, list[str]]:
    recipe, overrides = None, []
    for item in items:
        if "=" not in item:
            raise ConfigError(f"argument {item!r}: expected recipe=NAME or key=value")
        if item.split("=", 1)[0] == "recipe":
            recipe = item.split("=", 1)[1]
        else:
            overrides.append(item)
    return recipe, overrides


def run_folder(ckpt: Path) -> Path:
    """The run folder of a checkpoint (``<run>/checkpoints/x.ckpt`` -> ``<run>``)."""
    return ckpt.parent.parent if ckpt.parent.name == "checkpoints" else ckpt.parent


def resolve_recipe(recipe: str | None, overrides: list[str], checkpoint: Path | None) -> dict:
    """``recipe=NAME`` (or the checkpoint's stored recipe) with the overrides, as plain containers."""
    from omegaconf import OmegaConf

    from ..config import load_recipe, to_plain
    from ..retarget import load_checkpoint

    if recipe is not None:
        return to_plain(load_recipe(recipe, overrides))
    if checkpoint is None:
        raise ConfigError("meshret evaluate --ckpt none: give the data recipe with recipe=NAME "
                          "(there is no checkpoint to take it from)")
    stored = load_checkpoint(checkpoint)["meshret"]["recipe"]
    with tempfile.TemporaryDirectory(prefix="meshret-eval-") as tmp:
        path = Path(tmp) / f"{stored.get('name', 'checkpoint')}.yaml"
        path.write_text(OmegaConf.to_yaml(OmegaConf.create(stored)))
        return to_plain(load_recipe(str(path), overrides))


def _names(ckpts: list[Path], given: list[str] | None) -> list[str]:
    from ..retarget import load_checkpoint

    if given:
        if len(given) != len(ckpts):
            raise ConfigError(f"--name: {len(given)} names for {len(ckpts)} checkpoints (give one per checkpoint, "
                              "'none' excluded)")
        names = list(given)
    elif len(ckpts) == 1:
        names = ["MeshRet"]
    else:
        names = [str(load_checkpoint(c)["meshret"]["recipe"].get("name") or run_folder(c).name) for c in ckpts]
    out = []
    for n in names:
        if n in ("Source", "Copy") or "+refine" in n:
            raise ConfigError(f"--name {n!r}: reserved row name (Source, Copy and NAME+refineN are the tool's own)")
        base, k = n, 2
        while n in out:
            n, k = f"{base}-{k}", k + 1
        out.append(n)
    return out


def run(args) -> int:
    from .common import check_steps

    check_steps("--refine", args.refine)
    import torch

    from ..evaluate import evaluate, format_table, write_outputs
    from ..retarget import Retargeter
    from ..training import import_plugins

    recipe_name, overrides = _split(args.overrides)
    with_copy = any(c.lower() == "none" for c in args.ckpt)
    ckpts = [Path(c) for c in args.ckpt if c.lower() != "none"]
    for c in ckpts:
        if not c.is_file():
            raise CheckpointError(f"{c}: no such checkpoint")
    if args.refine < 0:
        raise ConfigError(f"--refine: steps must be >= 0, got {args.refine}")
    if args.max_items is not None and args.max_items < 0:
        raise ConfigError(f"--max-items: must be >= 0, got {args.max_items}")
    if args.penetration_stride < 1:
        raise ConfigError(f"--penetration-stride: must be >= 1, got {args.penetration_stride}")
    names = _names(ckpts, args.name)
    out = Path(args.out) if args.out else (run_folder(ckpts[0]) if len(ckpts) == 1 else Path("evaluation"))
    if out.exists() and not out.is_dir():
        raise FileFormatError(out, "the output path exists and is not a folder")
    recipe = resolve_recipe(recipe_name, overrides, ckpts[0] if ckpts else None)
    import_plugins(recipe.get("plugins"))
    if recipe.get("threads"):
        torch.set_num_threads(int(recipe["threads"]))
    models = {n: Retargeter.from_checkpoint(c) for n, c in zip(names, ckpts)}
    refine = {}
    if args.refine:
        refine = {n: args.refine for n in models}
        if with_copy or not models:
            refine["Copy"] = args.refine
    print(f"# meshret evaluate: recipe {recipe.get('name')}" + (f" with {' '.join(overrides)}" if overrides else "")
          + (f"; {', '.join(f'{n} = {c}' for n, c in zip(names, ckpts))}" if ckpts else "; no checkpoint"),
          flush=True)
    result = evaluate(recipe, models, refine, max_items_per_split=args.max_items, metrics_layout=args.metrics_layout,
                      penetration_stride=args.penetration_stride,
                      checkpoints={n: str(c) for n, c in zip(names, ckpts)}, progress=True)
    print(format_table(result), end="")
    paths = write_outputs(result, out)
    print(f"wrote {paths['json']} and {paths['markdown']} ({result['meta']['seconds']['total']:.1f} s)")
    from ..render.plots import plot_evaluation

    print(f"wrote {plot_evaluation(result, args.plot or out / 'evaluation.png')}")
    return 0
