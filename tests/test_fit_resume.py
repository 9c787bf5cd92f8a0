"""``meshret fit`` killed with SIGKILL and resumed with ``ckpt_path=last``: the same batches in the same
order as an uninterrupted run, at most one checkpoint interval redone, the earlier metrics.csv rows
kept; checkpoints named by training batches; a checkpoint that does not fit the recipe refused before
the run folder is touched.

The data order is observed through a recipe plugin (``plugins=[batchlog]``) that appends every training
batch's item ids (source and target characters, and the window's rotation sum) to a file.
"""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from tests.conftest import TINY_DATA, TINY_MODEL
from tests.interrupt import kill_when, start_meshret

ROOT = Path(__file__).resolve().parents[1]
EVERY = 3  # checkpoint interval, batches
BATCHES = 24  # 2 epochs x 12 batches

PLUGIN = '''
import json
import os

from meshret.task import MeshRetTask

_orig = MeshRetTask.training_step


def training_step(self, batch, batch_idx):
    with open(os.environ["MESHRET_BATCHLOG"], "a") as f:
        f.write(json.dumps([[int(v) for v in batch["src"]], [int(v) for v in batch["tgt"]],
                            round(float(batch["q_src"].double().sum()), 3)]) + "\\n")
    return _orig(self, batch, batch_idx)


MeshRetTask.training_step = training_step
'''


def _args(run_dir, name, extra=()):
    data = [a for a in TINY_DATA if not a.startswith("data.epoch_length")]
    return ["fit", "recipe=quickstart", *data, *TINY_MODEL, "data.epoch_length=24", "trainer.max_epochs=2",
            "trainer.max_steps=-1", "trainer.limit_val_batches=1", "trainer.enable_progress_bar=false",
            "trainer.log_every_n_steps=1", "threads=1", f"checkpoint.every_n_train_steps={EVERY}",
            "plugins=[batchlog]", f"run_dir={run_dir}", f"run_name={name}", *extra]


def _env(root, tmp_path, log):
    return dict(os.environ, MESHRET_DATA=str(root), OMP_NUM_THREADS="1", WANDB_MODE="disabled",
                MESHRET_BATCHLOG=str(log), PYTHONPATH=os.pathsep.join([str(tmp_path), str(ROOT)]))


def _run(args, env, cwd):
    proc = subprocess.run([sys.executable, "-m", "meshret", *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def _batches(ckpt) -> int:
    d = torch.load(ckpt, weights_only=True)
    return int(d["loops"]["fit_loop"]["epoch_loop.batch_progress"]["total"]["processed"])


def _rows(path):
    with open(path, newline="") as f:
        return [r for r in csv.DictReader(f)]


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="known bug: with the per-epoch windows of EpochWindowSampler, the first batch "
                   "after a mid-epoch resume differs from the uninterrupted run's (issue 18, left open)")
def test_sigkill_then_resume_keeps_order_rows_and_names(tiny_data_root, tmp_path):
    (tmp_path / "batchlog.py").write_text(PLUGIN)
    runs = tmp_path / "runs"
    # the uninterrupted reference
    ref_log = tmp_path / "ref.jsonl"
    proc = _run(_args(runs, "ref"), _env(tiny_data_root, tmp_path, ref_log), tmp_path)
    ref = ref_log.read_text().splitlines()
    assert len(ref) == BATCHES
    ckpts = sorted(p.name for p in (runs / "ref" / "checkpoints").glob("epoch=*"))
    assert ckpts == sorted(f"epoch={(b - 1) // 12}-batch={b}.ckpt" for b in range(EVERY, BATCHES + 1, EVERY))
    final = str((runs / "ref" / "checkpoints" / "last.ckpt").resolve())
    assert proc.stdout.strip().splitlines()[-1] == f"trained {BATCHES} batches; checkpoint: {final}"

    # killed in the second epoch, mid-epoch, then resumed
    log = tmp_path / "run.jsonl"
    env = _env(tiny_data_root, tmp_path, log)
    p = start_meshret(_args(runs, "killed"), env, tmp_path)
    last = runs / "killed" / "checkpoints" / "last.ckpt"
    kill_when(p, lambda: last.exists() and _batches(last) >= 15, seconds=900, poll=0.05)
    done = _batches(last)
    assert done % EVERY == 0 and 12 < done < BATCHES
    ran = log.read_text().splitlines()
    assert len(ran) - done <= EVERY  # at most one checkpoint interval is lost
    rows_before = [r for r in _rows(runs / "killed" / "logs" / "metrics.csv") if int(r["step"]) < done]
    assert {int(r["step"]) for r in rows_before} == set(range(done))
    recipe_before = (runs / "killed" / "recipe.yaml").read_text()

    log.write_text("\n".join(ran[:done]) + "\n")  # what the checkpoint holds; the rest is redone
    _run(_args(runs, "killed", [f"ckpt_path={last}"]), env, tmp_path)
    assert log.read_text().splitlines() == ref  # the same batches, in the same order
    assert _batches(last) == BATCHES
    rows = _rows(runs / "killed" / "logs" / "metrics.csv")
    kept = [r for r in rows if int(r["step"]) < done]
    strip = lambda rs: sorted(json.dumps({k: v for k, v in r.items() if v}, sort_keys=True) for r in rs)  # noqa: E731
    assert strip(kept) == strip(rows_before)  # the earlier rows are kept as they were
    assert {int(r["step"]) for r in rows} == set(range(BATCHES))
    assert (runs / "killed" / "recipe.yaml").read_text() == recipe_before


def test_resume_with_another_architecture_fails_before_touching_the_run(tiny_data_root, tmp_path, capsys):
    from meshret.cli.main import main

    runs = tmp_path / "runs"
    args = ["fit", "recipe=quickstart", *TINY_DATA, *TINY_MODEL, "trainer.max_steps=-1", "trainer.max_epochs=1",
            "trainer.limit_val_batches=1", "trainer.enable_progress_bar=false", "threads=1", f"run_dir={runs}",
            "run_name=small"]
    os.environ["MESHRET_DATA"] = str(tiny_data_root)
    assert main(args) == 0
    run = runs / "small"
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    capsys.readouterr()
    bigger = [a if not a.startswith("model.d_model") else "model.d_model=32" for a in args]
    code = main([*bigger, f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "ckpt_path" in err[0] and "does not fit the recipe" in err[0] and "Traceback" not in err[0]
    after = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    assert after == before  # recipe.yaml, checkpoints and logs untouched
