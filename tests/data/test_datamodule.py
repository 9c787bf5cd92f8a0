"""The DataModule over the real Mixamo folder and over the procedural default: shapes and splits."""

import pytest
import torch

from meshret.data.datamodule import RetargetDataModule
from meshret.data.splits import SPLITS, make_split
from tests.conftest import shared_path


def test_splits_are_disjoint_as_named():
    chars = [f"c{i}" for i in range(8)]
    motions = [f"m{i}" for i in range(10)]
    s = make_split(chars, motions, unseen_characters=0.25, unseen_motions=0.3, seed=1)
    assert set(s.seen_characters).isdisjoint(s.unseen_characters) and len(s.unseen_characters) == 2
    assert set(s.seen_motions).isdisjoint(s.unseen_motions) and len(s.unseen_motions) == 3
    assert make_split(chars, motions, 0.25, 0.3, seed=1) == s
    named = make_split(chars, motions, ["c1"], ["m2", "m3"])
    assert named.unseen_characters == ["c1"] and named.unseen_motions == ["m2", "m3"]


@pytest.mark.slow
def test_mixamo_folder_datamodule(tmp_path):
    root = shared_path("mixamo")
    dm = RetargetDataModule({"type": "mixamo_folder", "root": str(root), "max_frames": 90,
                             "characters": ["Mousey", "Sporty_Granny", "AJ", "Warrok_W_Kurniawan"]},
                            {"unseen_characters": ["Warrok_W_Kurniawan"], "unseen_motions": ["Gangnam Style"]},
                            window=30, batch_size=4, epoch_length=8, val_per_split=4)
    dm.setup()
    b = next(iter(dm.train_dataloader()))
    assert b["q_src"].shape == (4, 30, 22, 6) and b["root_src"].shape == (4, 30, 3)
    names = dm.library.character_names
    # training uses seen characters and seen motions only
    for i in range(len(dm.train_set)):
        item = dm.train_set[i]
        assert names[item["src"]] != "Warrok_W_Kurniawan" and names[item["tgt"]] != "Warrok_W_Kurniawan"
    train_motions = {dm.library.clips[c].motion for c in dm.train_set.clips}
    assert "Gangnam Style" not in train_motions
    for split in SPLITS:
        ds = dm.val_sets[split]
        for ci, _, t in ds.items:
            clip = dm.library.clips[ci]
            assert (clip.motion == "Gangnam Style") == split.endswith("UM")
            assert (names[t] == "Warrok_W_Kurniawan") == split.startswith("UC")
    assert dm.bank.sensors.shape == (4, 288, 4, 3)
    # the Mixamo clips are 60 fps files served at 30 fps
    assert all(c.fps == 30.0 for c in dm.library.clips)


def test_procedural_datamodule_has_ground_truth(tiny_data_root):
    dm = RetargetDataModule({"type": "procedural", "n_characters": 4, "variations": 1, "workers": 1,
                             "progress": False}, {"unseen_characters": 0.25, "unseen_motions": 0.2},
                            window=16, batch_size=8, epoch_length=16, val_per_split=3)
    dm.setup()
    b = next(iter(dm.train_dataloader()))
    assert b["has_gt"].all()
    same = b["src"] == b["tgt"]
    assert torch.equal(b["q_gt"][same], b["q_src"][same])
