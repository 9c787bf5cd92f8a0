"""Seconds per training step of recipes (batch 32, 30 frames), side by side, on this CPU.

    python benchmarks/bench_train_step.py [--recipe pretrained meshret] [--repeats 2] [--threads 2]
                                          [--plain]

``--recipe`` (alias ``--recipes``) defaults to the shipped recipe ``pretrained`` and the paper's
``meshret``; a recipe that does not exist is reported and skipped. ``--plain`` adds, for every recipe
whose DMI encoder has one, a row with the encoder's plain arithmetic (``DMIEncoder.fast = False``, the
code before the fast path) on the same batches.

A step is what ``MeshRetTask.training_step`` does: sensor FK of the source, pair selection, D_A, the
network, sensor FK of the prediction, D̂_B, the losses, the generator backward and step, and the
discriminator step. Data comes from the tiny procedural dataset (built once into $MESHRET_DATA).
Reports the median over ``--repeats`` steps after ``--warmup`` untimed steps (wall seconds, and the
process's CPU seconds, which a busy machine disturbs less), side by side in one run, with the load
average. Threads: ``torch.set_num_threads(--threads)``; OMP_WAIT_POLICY is PASSIVE.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch  # noqa: E402


def step_seconds(recipe_name: str, repeats: int, batch: int, warmup: int = 1, plain: bool = False):
    """(wall seconds, CPU seconds) of ``repeats`` training steps."""
    from meshret.config import load_recipe, to_plain
    from meshret.losses.adversarial import discriminator_loss
    from meshret.task import MeshRetTask
    from meshret.training import make_datamodule

    overrides = [f"data.batch_size={batch}", "data.window=30", f"data.epoch_length={batch * (repeats + warmup + 1)}"]
    recipe = to_plain(load_recipe(recipe_name, overrides))
    # every recipe on the same small procedural set (the shipped one's combines real folders)
    recipe["data"]["dataset"] = {"type": "procedural", "n_characters": 4, "variations": 1, "seed": 0}
    recipe["data"]["split"] = {"unseen_characters": 0.25, "unseen_motions": 0.2, "seed": 0}
    dm = make_datamodule(recipe)
    dm.setup()
    task = MeshRetTask(recipe, bank=dm.bank)
    if task.needs_samples:
        task.attach_characters(dm.library.characters[n] for n in dm.bank.names)
    if plain:
        task.net.dmi.fast = False
    opt_g, opt_d = task.configure_optimizers()
    it = iter(dm.train_dataloader())
    times, cpu = [], []
    for i in range(repeats + warmup):
        b = next(it)
        t0, c0 = time.perf_counter(), time.process_time()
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
            cpu.append(time.process_time() - c0)
    return times, cpu


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--warmup", type=int, default=1, help="untimed steps first (0 for the slow full recipe)")
    ap.add_argument("--recipe", "--recipes", dest="recipes", nargs="+", default=["pretrained", "meshret"])
    ap.add_argument("--plain", action="store_true", help="also time the DMI encoder's plain arithmetic")
    args = ap.parse_args(argv)
    from _common import existing_recipes, load_line

    torch.set_num_threads(args.threads)
    print(f"threads {torch.get_num_threads()}, {load_line()}", flush=True)
    rows = []
    for name in existing_recipes(args.recipes):
        for plain in ((False, True) if args.plain else (False,)):
            try:
                t, c = step_seconds(name, args.repeats, args.batch, args.warmup, plain)
            except AttributeError:  # no DMI encoder with a plain path
                continue
            label = name + (" (plain encoder)" if plain else "")
            rows.append((label, statistics.median(t), t))
            print(f"{label:<26} batch {args.batch} x 30 frames: median {statistics.median(t):8.2f} s/step, "
                  f"CPU {statistics.median(c):8.2f} s  ({', '.join(f'{x:.2f}' for x in t)}; "
                  f"load {os.getloadavg()[0]:.1f})", flush=True)
    if len(rows) > 1:
        base = rows[0][1]
        for name, med, _ in rows[1:]:
            print(f"{name} / {rows[0][0]} = {med / base:.2f}x")


if __name__ == "__main__":
    main()
