"""The batched inference path of ``Retargeter`` against the window-by-window one.

A tiny random-weight model (its residual head randomised, so the output is not Copy) on a small
procedural pair: every window the batched path produces (clip field computed once, sliced per window,
geometry latents once) equals what ``task.retarget`` gives on that window alone, so the cross-faded
clips agree everywhere, seams included.
"""

from __future__ import annotations

import pytest
import torch

from meshret.config import load_recipe, to_plain
from meshret.bank import CharacterBank
from meshret.retarget import Retargeter
from meshret.rotations import matrix_to_6d, rotation_6d_to_matrix

TINY = ["model.d_model=16", "model.layers=1", "model.heads=2", "model.ff=16", "model.pointnet_layers=3",
        "field.L=4"]


@pytest.fixture(scope="module")
def pair_bank():
    from meshret.procedural.bodies import make_character

    a = make_character("average", seed=0, name="a", resolution=40)
    b = make_character("cartoon", seed=1, name="b", resolution=40)
    return CharacterBank.from_characters([a, b], "paper")


def clip(T: int, seed: int = 0):
    """(T, 22, 6) smooth random local rotations (up to ~35°) and a (T, 3) root path, cm."""
    g = torch.Generator().manual_seed(seed)
    t = torch.linspace(0, 1, T)[:, None, None]
    amp, freq, phase = torch.rand(3, 1, 22, 3, generator=g)
    aa = 0.6 * (amp - 0.5) * torch.sin(2 * torch.pi * (1 + 3 * freq) * t + 6 * phase)  # (T, 22, 3) axis-angle
    skew = torch.zeros(T, 22, 3, 3)
    skew[..., 0, 1], skew[..., 0, 2], skew[..., 1, 2] = -aa[..., 2], aa[..., 1], -aa[..., 0]
    R = torch.linalg.matrix_exp(skew - skew.transpose(-1, -2))
    root = torch.stack([30 * t[:, 0, 0], 90 + 3 * torch.sin(9 * t[:, 0, 0]), 10 * t[:, 0, 0]], -1)
    return matrix_to_6d(R), root


def tiny_retargeter(recipe: str, seed: int = 0) -> Retargeter:
    from meshret.task import MeshRetTask

    torch.manual_seed(seed)
    task = MeshRetTask(to_plain(load_recipe(recipe, TINY)))
    torch.nn.init.normal_(task.net.transformer.head.weight, std=0.05)  # zero-initialised: would be Copy
    return Retargeter(task, window=8, overlap=3)


@pytest.mark.parametrize("recipe", ["meshret", "meshret_clean"])
def test_batched_windows_equal_the_windowed_path(pair_bank, recipe):
    r = tiny_retargeter(recipe)
    r.segment = 7  # the clip's field in pieces that do not line up with the windows
    q, root = clip(41)
    starts = r._windows(41)
    assert len(starts) >= 7 and starts[-1] == 41 - 8
    src, tgt = pair_bank.select(torch.tensor([0])), pair_bank.select(torch.tensor([1]))
    with torch.no_grad():
        per_window = torch.stack([r.task.retarget(q[None, s:s + 8], root[None, s:s + 8], src, tgt)[0]["q"][0]
                                  for s in starts])
        batched = r._window_outputs(q, root, src, tgt, starts, 8)
    assert (per_window - q[torch.tensor(starts)[:, None] + torch.arange(8)]).abs().max() > 1e-2  # not Copy
    torch.testing.assert_close(batched, per_window, atol=1e-5, rtol=1e-5)

    old = r._network(q, root, pair_bank, batched=False)
    new = r._network(q, root, pair_bank, batched=True)
    torch.testing.assert_close(new, old, atol=1e-5, rtol=1e-5)
    # the rotations themselves: at most a small angle apart anywhere (in the cross-faded overlaps too)
    Rn, Ro = rotation_6d_to_matrix(new), rotation_6d_to_matrix(old)
    cos = ((Rn * Ro).sum((-1, -2)) - 1) / 2
    assert torch.rad2deg(torch.arccos(cos.clamp(-1, 1))).max() < 0.05


def test_networks_outside_the_paper_wiring_are_batched_through_task_retarget(pair_bank):
    """A DMI encoder that mixes frames (not ``frame_local``) must see each window's own field."""
    r = tiny_retargeter("meshret", seed=1)
    r.task.net.dmi.frame_local = False
    q, root = clip(30, seed=2)
    r.window_batch = 2
    with torch.no_grad():
        torch.testing.assert_close(r._network(q, root, pair_bank, batched=True),
                                   r._network(q, root, pair_bank, batched=False), atol=1e-5, rtol=1e-5)


def test_short_clip_is_one_window(pair_bank):
    r = tiny_retargeter("meshret", seed=2)
    q, root = clip(5, seed=3)
    with torch.no_grad():
        torch.testing.assert_close(r._network(q, root, pair_bank), r._network(q, root, pair_bank, batched=False),
                                   atol=1e-5, rtol=1e-5)


def test_light_network_batched_from_clip_latents_equals_the_windowed_path(pair_bank):
    """The light network (recipe ``pretrained``'s ``meshret_light``, which reads the Copy pose's field):
    its per-frame latents are computed once for the clip, only its temporal head per window; every
    window equals the network run on that window alone (``task.retarget``)."""
    from meshret.inference import RetargetNetwork

    torch.manual_seed(3)
    net = RetargetNetwork(to_plain(load_recipe("pretrained", ["model.d_model=16", "model.layers=1", "model.heads=2",
                                                              "model.ff=16", "model.widths=[8,8,16]"])))
    torch.nn.init.normal_(net.net.head.weight, std=0.05)  # zero-initialised: would be Copy
    r = Retargeter(net, window=8, overlap=3)
    r.segment, r.window_batch = 7, 3  # pieces and batches that do not line up with the windows
    r.feature_stride = 1  # the recipe's latents on every 3rd frame: the next test
    q, root = clip(41, seed=4)
    starts = r._windows(41)
    src, tgt = pair_bank.select(torch.tensor([0])), pair_bank.select(torch.tensor([1]))
    with torch.no_grad():
        per_window = torch.stack([net.retarget(q[None, s:s + 8], root[None, s:s + 8], src, tgt)[0]["q"][0]
                                  for s in starts])
        batched = r._window_outputs(q, root, src, tgt, starts, 8)
        assert (per_window - q[torch.tensor(starts)[:, None] + torch.arange(8)]).abs().max() > 1e-2  # not Copy
        torch.testing.assert_close(batched, per_window, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(r._network(q, root, pair_bank, batched=True),
                                   r._network(q, root, pair_bank, batched=False), atol=1e-5, rtol=1e-5)


def test_light_network_latents_on_every_nth_frame_are_interpolated_between(pair_bank):
    """``model.feature_stride`` (or ``Retargeter.feature_stride``): the per-frame latents are computed on
    frames 0, n, 2n, ... and the last, exactly as on every frame there, and linear in between."""
    from meshret.errors import ConfigError
    from meshret.inference import RetargetNetwork

    small = ["model.d_model=16", "model.layers=1", "model.heads=2", "model.ff=16", "model.widths=[8,8,16]"]
    torch.manual_seed(5)
    net = RetargetNetwork(to_plain(load_recipe("pretrained", small + ["model.feature_stride=3"])))
    assert net.net.feature_stride == 3
    r = Retargeter(net, window=8, overlap=3)
    r.segment = 7
    q, root = clip(41, seed=6)
    src, tgt = pair_bank.select(torch.tensor([0])), pair_bank.select(torch.tensor([1]))
    with torch.no_grad():
        strided = r._clip_frame_features(q, root, src, tgt)
        r.feature_stride = 1
        every = r._clip_frame_features(q, root, src, tgt)
    assert strided.shape == every.shape == (41, 16)
    kept = [0, 3, 6, 9, 12, 15, 18, 21, 24, 27, 30, 33, 36, 39, 40]
    torch.testing.assert_close(strided[kept], every[kept], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(strided[4], every[3] + (every[6] - every[3]) / 3, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(strided[5], every[3] + 2 * (every[6] - every[3]) / 3, atol=1e-5, rtol=1e-5)
    assert (strided[4] - every[4]).abs().max() > 1e-4  # the frames between are not computed
    for bad in ("0", "1.5", "true"):
        with pytest.raises(ConfigError, match="model.feature_stride"):
            RetargetNetwork(to_plain(load_recipe("pretrained", small + [f"model.feature_stride={bad}"])))
