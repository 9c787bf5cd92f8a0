"""Frame ranges run side by side on threads give exactly what one call over all frames gives."""

from __future__ import annotations

import os

import pytest
import torch

from meshret import frame_threads
from meshret.frame_threads import frame_ranges, map_frame_ranges


@pytest.mark.parametrize("total,parts,most", [(10, 2, None), (11, 3, None), (601, 2, 150), (5, 8, None), (0, 2, None)])
def test_frame_ranges_cover_every_frame_once_in_order(total, parts, most):
    ranges = frame_ranges(total, parts, most)
    frames = [t for a, b in ranges for t in range(a, b)]
    assert frames == list(range(total))
    assert all(b > a for a, b in ranges) or total == 0
    if most:
        assert max(b - a for a, b in ranges) <= most
    sizes = [b - a for a, b in ranges]
    assert max(sizes) - min(sizes) <= 1  # near-equal


def test_split_equals_one_call_and_restores_the_thread_count():
    x = torch.randn(200, 64, 3)
    w = torch.randn(3, 3)

    def work(a, b):
        return torch.tanh(x[a:b] @ w).cumsum(1), os.getpid()

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with torch.no_grad():
            pieces = map_frame_ranges(work, 200, threads=2, least=8)
        assert torch.get_num_threads() == 2  # the workers' single intra-op thread is not left behind
    finally:
        torch.set_num_threads(before)
    assert len(pieces) == 2
    torch.testing.assert_close(torch.cat([p for p, _ in pieces]), torch.tanh(x @ w).cumsum(1), rtol=0, atol=0)


def test_split_under_inference_mode_keeps_it_in_the_workers():
    """Lightning validates under ``torch.inference_mode``: the workers run in it too, so in-place work on
    the caller's (inference) tensors is allowed there as it is in the caller."""
    with torch.inference_mode():
        x = torch.zeros(64, 3)

        def work(a, b):
            x[a:b] += 1.0  # an in-place update of an inference tensor: an error outside inference mode
            return torch.is_inference_mode_enabled()

        assert map_frame_ranges(work, 64, threads=2, least=8) == [True, True]
    assert (x == 1.0).all()


def test_no_split_with_gradients_or_when_off_or_small():
    calls = []

    def work(a, b):
        calls.append((a, b))
        return b - a

    assert map_frame_ranges(work, 100, threads=2) == [100]  # grad mode on: the caller's thread, one call
    with torch.no_grad():
        calls.clear()
        assert map_frame_ranges(work, 20, threads=2, least=16) == [20]  # under 2 x least frames
        frame_threads.enabled = False
        try:
            assert map_frame_ranges(work, 100, threads=2) == [100]
        finally:
            frame_threads.enabled = True
        assert map_frame_ranges(work, 100, threads=2) == [50, 50]
        assert map_frame_ranges(work, 100, threads=2, most=30) == [25, 25, 25, 25]


def test_arm_placement_is_the_same_split_or_not(tiny_library):
    """The output stage (its push-out and solve run frame ranges on threads) on a generated contact clip
    gives bit for bit what it gives with the split off."""
    from meshret.motion import Motion
    from meshret.retarget import Retargeter

    clip = next(c for c in tiny_library.clips if c.motion == "hand_on_chest_00")
    source = tiny_library.characters[clip.character]
    target = next(c for n, c in tiny_library.characters.items() if n != clip.character)
    motion = Motion(clip.root, clip.rotations, clip.fps).resample(30.0)
    r = Retargeter.copy()
    options = {"stride": 3, "passes": 3}
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with torch.no_grad():
            split = r.retarget(motion, source, target, place_arms=options).rotations
            frame_threads.enabled = False
            serial = r.retarget(motion, source, target, place_arms=options).rotations
    finally:
        frame_threads.enabled = True
        torch.set_num_threads(before)
    assert motion.num_frames >= 32  # long enough to be split
    assert (split - r.retarget(motion, source, target).rotations).abs().max() > 1e-2  # the stage moved the arms
    torch.testing.assert_close(split, serial, rtol=0, atol=0)
