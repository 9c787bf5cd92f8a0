"""Resume an interrupted run from its last checkpoint; log to wandb offline without a network."""

import hashlib
import json
import os

import imageio.v3 as iio
import numpy as np
import pytest
import torch

from tests.conftest import TINY_DATA, TINY_MODEL
from tests.interrupt import kill_when, start_meshret
from tests.test_fit_cli import run_cli


def _args(run_dir, extra=()):
    return ["fit", "recipe=quickstart", *TINY_DATA, *TINY_MODEL, "data.epoch_length=64", "trainer.max_epochs=2",
            "trainer.max_steps=-1", "trainer.limit_val_batches=1", "trainer.enable_progress_bar=false", "threads=1",
            "checkpoint.every_n_train_steps=4", f"run_dir={run_dir}", "run_name=interrupted", *extra]


@pytest.mark.slow
def test_kill_mid_epoch_then_resume(tiny_data_root, tmp_path):
    env = dict(os.environ, MESHRET_DATA=str(tiny_data_root), OMP_NUM_THREADS="1", WANDB_MODE="disabled")
    run_dir = tmp_path / "runs"
    proc = start_meshret(_args(run_dir), env, tmp_path)
    last = run_dir / "interrupted" / "checkpoints" / "last.ckpt"
    kill_when(proc, lambda: last.exists() and torch.load(last, weights_only=True)["global_step"] >= 4, seconds=300,
              poll=0.2)
    killed = torch.load(last, weights_only=True)
    assert 0 < killed["global_step"] < 128  # 2 epochs x 32 batches x 2 optimizers
    run_cli(["fit", *_args(run_dir)[1:], f"ckpt_path={last}"], tiny_data_root, tmp_path)
    final = torch.load(last, weights_only=True)
    assert final["global_step"] == 128 and final["epoch"] >= 1
    assert final["global_step"] > killed["global_step"]


@pytest.mark.slow
def test_wandb_offline_run_folder(tiny_data_root, tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    (tmp_path / "tmp").mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))  # the run's temporary files land here
    proc = run_cli(["fit", "recipe=quickstart", *TINY_DATA, *TINY_MODEL, "trainer.max_epochs=1", "trainer.max_steps=-1",
                    "trainer.limit_val_batches=1", "trainer.enable_progress_bar=false", "threads=1", "logger.type=wandb",
                    "trainer.log_every_n_steps=1",
                    f"run_dir={tmp_path / 'runs'}"], tiny_data_root, tmp_path)
    runs = list((tmp_path / "runs").glob("*/wandb/offline-run-*"))
    assert len(runs) == 1, proc.stdout[-2000:]
    history = _history(runs[0])
    for key in ("train/loss", "train/dmi", "val/contact_error"):
        assert key in history, sorted(history)
    # val/clip, the ValidationClip callback's rendered clip through the logger's log_video: wandb stores a
    # media value as nested items (["val/clip", "_type"], [..., "videos"], ...), the file under files/
    clip = history["val/clip"]
    assert clip["_type"] == "videos" and clip["count"] == 1, clip
    (video,) = clip["videos"]
    gif = runs[0] / "files" / video["path"]
    assert video["_type"] == "video-file" and gif.suffix == ".gif"
    assert hashlib.sha256(gif.read_bytes()).hexdigest() == video["sha256"]
    frames = iio.imread(gif, index=None)
    assert frames.shape[0] == 8 and frames.shape[1] == 160  # ValidationClip's max_frames, height
    assert np.abs(frames[1:].astype(int) - frames[0]).max() > 0  # the clip moves
    assert not list((tmp_path / "tmp").glob("meshret-clip-*"))  # its temporary folder is removed


def _history(run_folder) -> dict:
    """The last value of every history key of an offline wandb run (``run-*.wandb``), values JSON-decoded;
    a nested item (a media value: ``nested_key`` [key, field]) becomes ``{field: value}`` under its key."""
    from wandb.proto import wandb_internal_pb2 as pb

    from tests.test_sweep import wandb_records

    history: dict = {}
    for f in run_folder.glob("*.wandb"):
        for payload in wandb_records(f):
            rec = pb.Record()
            rec.ParseFromString(payload)
            if rec.WhichOneof("record_type") != "history":
                continue
            for item in rec.history.item:
                value = json.loads(item.value_json)
                if item.key:
                    history[item.key] = value
                else:
                    key, *field = item.nested_key
                    history.setdefault(key, {})["/".join(field)] = value
    return history
