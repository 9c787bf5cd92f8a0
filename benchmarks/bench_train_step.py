"""Seconds per training step of the full recipe (batch 32, 30 frames) beside quickstart, on this CPU.

    python benchmarks/bench_train_step.py [--repeats 2] [--threads 2] [--recipes meshret quickstart]

A step is what ``MeshRetTask.training_step`` does: sensor FK of the source, pair selection, D_A, the
network, sensor FK of the prediction, D̂_B, the losses, the generator backward and step, and the
discriminator step. Data comes from the tiny procedural dataset (built once into $MESHRET_DATA).
Reports the median over ``--repeats`` steps after ``--warmup`` untimed steps, side by side in one run.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch  # noqa: E402


def step_seconds(recipe_name: str, repeats: int, batch: int, warmup: int = 1) -> list[float]:
    from meshret.config import load_recipe, to_plain
    from meshret.losses.adversarial import discriminator_loss
    from meshret.task import MeshRetTask
    from meshret.training import make_datamodule

    overrides = ["data.dataset.n_characters=4", "data.dataset.variations=1", f"data.batch_size={batch}",
                 "data.window=30", "data.epoch_length=64"]
    recipe = to_plain(load_recipe(recipe_name, overrides))
    dm = make_datamodule(recipe)
    dm.setup()
    task = MeshRetTask(recipe, bank=dm.bank)
    opt_g, opt_d = task.configure_optimizers()
    it = iter(dm.train_dataloader())
    times = []
    for i in range(repeats + warmup):
        b = next(it)
        t0 = time.perf_counter()
        ctx = task.loss_context(b)
        total, _ = task.losses(ctx)
        opt_g.zero_grad()
        total.backward()
        opt_g.step()
        d = discriminator_loss(task.disc(b["q_src"]), task.disc(ctx["q_pred"].detach()))
        opt_d.zero_grad()
        d.backward()
        opt_d.step()
        if i >= warmup:
            times.append(time.perf_counter() - t0)
    return times


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--warmup", type=int, default=1, help="untimed steps first (0 for the slow full recipe)")
    ap.add_argument("--recipes", nargs="+", default=["quickstart", "meshret"])
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rows = []
    for name in args.recipes:
        t = step_seconds(name, args.repeats, args.batch, args.warmup)
        rows.append((name, statistics.median(t), t))
        print(f"{name:<12} batch {args.batch} x 30 frames: median {statistics.median(t):8.2f} s/step  ({', '.join(f'{x:.2f}' for x in t)})",
              flush=True)
    if len(rows) > 1:
        base = rows[0][1]
        for name, med, _ in rows[1:]:
            print(f"{name} / {rows[0][0]} = {med / base:.1f}x")


if __name__ == "__main__":
    main()
