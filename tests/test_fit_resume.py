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
import time

from meshret.task import MeshRetTask

_orig = MeshRetTask.training_step


def training_step(self, batch, batch_idx):
    with open(os.environ["MESHRET_BATCHLOG"], "a") as f:
        f.write(json.dumps([[int(v) for v in batch["src"]], [int(v) for v in batch["tgt"]],
                            round(float(batch["q_src"].double().sum()), 3)]) + "\\n")
    time.sleep(float(os.environ.get("MESHRET_BATCH_SLEEP", "0")))  # the run to be killed: time to catch it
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
    # a quarter second a batch: on a loaded machine the poller below (a torch.load per look) once saw the
    # run only after its last checkpoint; the data order does not depend on the pace
    p = start_meshret(_args(runs, "killed"), {**env, "MESHRET_BATCH_SLEEP": "0.25"}, tmp_path)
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


class _Indices(torch.utils.data.Dataset):
    def __len__(self):
        return 8

    def __getitem__(self, k):
        return torch.tensor(int(k))


def _toy_fit(ckpt_dir, seen, ckpt=None):
    """Three epochs of four batches of an :class:`EpochWindowSampler` (item k = window k % 8 of epoch
    k // 8) through meshret's ResumableLoader, its batch-count callback and batch checkpoint every batch."""
    import lightning as L
    from torch.utils.data import DataLoader

    from meshret.data.datamodule import EpochWindowSampler
    from meshret.training import ResumableLoader, make_checkpoint_callback, make_resume_callback

    class Toy(L.LightningModule):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Linear(1, 1)

        def training_step(self, batch, batch_idx):
            seen.append(batch.tolist())
            return self.w(batch.float()[:, None]).sum()

        def configure_optimizers(self):
            return torch.optim.SGD(self.parameters(), lr=0.0)

    loader = ResumableLoader(DataLoader(_Indices(), batch_size=2, sampler=EpochWindowSampler(8)))
    trainer = L.Trainer(max_epochs=3, logger=False, enable_progress_bar=False, enable_model_summary=False,
                        callbacks=[make_resume_callback(), make_checkpoint_callback(ckpt_dir, 1, True)],
                        use_distributed_sampler=False, num_sanity_val_steps=0, enable_checkpointing=True)
    trainer.fit(Toy(), train_dataloaders=loader, ckpt_path=ckpt)


def test_resume_from_any_batch_continues_the_epoch_window_order(tmp_path):
    """Fast check of the loader/sampler pair the SIGKILL test exercises end to end: a resume from the
    checkpoint after any batch (mid-epoch in the first or a later epoch, or at an epoch's end) goes on
    with exactly the batches the uninterrupted run trained next. The truth is the sampler's formula."""
    ref = []
    _toy_fit(tmp_path / "ref", ref)
    assert ref == [[k, k + 1] for k in range(0, 24, 2)]  # epoch e's windows are 8e..8e+7, in order
    for n in (2, 4, 5, 7, 9, 11):
        got = []
        _toy_fit(tmp_path / f"r{n}", got, str(tmp_path / "ref" / f"epoch={(n - 1) // 4}-batch={n}.ckpt"))
        assert got == ref[n:], f"resumed after batch {n}"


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
