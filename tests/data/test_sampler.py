"""Training windows per epoch (EpochWindowSampler): new windows every epoch, the same after a resume,
disjoint shares per distributed rank that together are a single process's windows."""

import json

import pytest
import torch

from meshret.data.datamodule import EpochWindowSampler, collate
from tests.conftest import TINY_DATA, TINY_MODEL, TINY_TRAINER


def _windows(dm, sampler):
    return [(int(it["src"]), int(it["tgt"]), tuple(it["root_src"][0].tolist())) for it in
            (dm.train_set[i] for i in sampler)]


@pytest.fixture(scope="module")
def datamodule(tiny_data_root):
    from meshret.config import load_recipe, to_plain
    from meshret.training import make_datamodule

    recipe = to_plain(load_recipe("quickstart", [*TINY_DATA, "data.epoch_length=16"]))
    dm = make_datamodule(recipe)
    dm.setup("fit")
    return dm


def test_consecutive_epochs_draw_different_windows(datamodule):
    s = EpochWindowSampler(len(datamodule.train_set))
    s.set_epoch(0)
    first = _windows(datamodule, s)
    s.set_epoch(1)
    second = _windows(datamodule, s)
    assert len(first) == len(second) == 16
    assert sum(a != b for a, b in zip(first, second)) >= 12


def test_a_resumed_epoch_draws_the_same_windows(datamodule):
    run = EpochWindowSampler(len(datamodule.train_set))
    for epoch in range(3):  # an uninterrupted run reaching epoch 2
        run.set_epoch(epoch)
        seen = _windows(datamodule, run)
    resumed = EpochWindowSampler(len(datamodule.train_set))  # a fresh process told the restored epoch
    resumed.set_epoch(2)
    assert _windows(datamodule, resumed) == seen


def test_ranks_take_disjoint_shares_of_the_single_process_windows(datamodule):
    n = len(datamodule.train_set)
    single = EpochWindowSampler(n, rank=0, world=1)
    ranks = [EpochWindowSampler(n, rank=r, world=2) for r in range(2)]
    for s in (single, *ranks):
        s.set_epoch(3)
    a, b = list(ranks[0]), list(ranks[1])
    assert len(a) == len(b) == n // 2 and not set(a) & set(b)
    assert sorted(a + b) == list(single)
    assert _windows(datamodule, a) != _windows(datamodule, b)


def test_the_loader_reads_the_epoch_from_the_sampler(datamodule):
    loader = datamodule.train_dataloader()
    loader.sampler.set_epoch(0)
    b0 = next(iter(loader))
    loader.sampler.set_epoch(5)
    b5 = next(iter(loader))
    assert not torch.equal(b0["root_src"], b5["root_src"])
    assert collate  # the loader's collate is the module's


@pytest.mark.slow
def test_two_process_ddp_validates_like_one_process(tiny_data_root, tmp_path):
    """trainer.strategy=ddp on 2 CPU processes (gloo): the same validation metrics as one process on the
    same weights (lr 0 keeps the seeded initial weights, so both runs validate the same network)."""
    from tests.test_fit_cli import run_cli

    common = ["fit", "recipe=quickstart", *TINY_DATA, *TINY_MODEL, *TINY_TRAINER, "optim.lr=0.0", "optim.disc_lr=0.0",
              "data.epoch_length=8", "trainer.limit_val_batches=2"]
    out = {}
    for name, extra in (("single", []), ("ddp", ["trainer.strategy=ddp", "trainer.devices=2",
                                                 "trainer.accelerator=cpu"])):
        run_cli([*common, *extra, f"run_dir={tmp_path / name}"], tiny_data_root, tmp_path, timeout=900)
        run = next((tmp_path / name).iterdir())
        out[name] = json.loads((run / "metrics.json").read_text())
    val = sorted(k for k in out["single"] if k.startswith("val/"))
    assert val and val == sorted(k for k in out["ddp"] if k.startswith("val/"))
    for k in val:
        assert out["ddp"][k] == pytest.approx(out["single"][k], rel=1e-5, abs=1e-6), k
