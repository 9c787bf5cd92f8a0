"""``meshret fit recipe=NAME key=value ...``: train a retargeter from a recipe.

Prints the resolved recipe, trains with a progress bar, and writes a run folder
``<run_dir>/<name>-<time>/`` holding ``recipe.yaml`` (resolved), ``checkpoints/`` (``last.ckpt`` and
``epoch=E-batch=N.ckpt`` checkpoints every ``checkpoint.every_n_train_steps`` training batches, written
atomically) and ``metrics.json`` (the last logged metrics); it ends with the absolute checkpoint path.
Resume an interrupted (even SIGKILLed) run with the same recipe and overrides plus
``ckpt_path=<run>/checkpoints/last.ckpt``: it goes on from the last checkpoint and keeps the earlier rows of
``logs/metrics.csv``; a checkpoint that does not fit the recipe fails before the run folder is touched.
"""

from __future__ import annotations


def add_arguments(p) -> None:
    p.add_argument("overrides", nargs="*", metavar="key=value",
                   help="recipe=NAME (default quickstart), ckpt_path=CKPT to resume, and recipe overrides")


def run(args) -> int:
    from omegaconf import OmegaConf

    from ..config import load_recipe, split_args, to_plain
    from ..training import fit

    recipe, meta, overrides = split_args(args.overrides)
    cfg = load_recipe(recipe, overrides)
    print(f"# meshret fit: recipe {recipe}" + (f" with {' '.join(overrides)}" if overrides else ""))
    print(OmegaConf.to_yaml(cfg, resolve=True))
    result = fit(to_plain(cfg), ckpt_path=meta.get("ckpt_path"), run_name=meta.get("run_name"))
    print(f"run folder: {result['run_dir']}")
    for k in sorted(result["metrics"]):
        if k.startswith("val/") and k.count("/") == 1:
            print(f"  {k} = {result['metrics'][k]:.4f}")
    print(f"trained {result['batches']} batches; checkpoint: {result['checkpoint']}")
    return 0
