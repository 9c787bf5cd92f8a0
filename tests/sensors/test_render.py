"""The headless sensor picture: written, small, and showing what it says it shows."""

from __future__ import annotations

import numpy as np
import torch

from meshret.motion import Motion
from meshret.render.sensors import render_sensors
from meshret.sensors import extract_sensors
from tests.sensors.synthetic import cylinder_character

# matplotlib's tab colours the picture draws with
GREEN, RED, BLUE, ORANGE = (44, 160, 44), (214, 39, 40), (31, 119, 180), (255, 127, 14)


def _pixels(path, rgb, tol=40) -> np.ndarray:
    """(H, W) bool: pixels within ``tol`` of ``rgb`` on every channel."""
    import imageio.v3 as iio

    img = iio.imread(path)[..., :3].astype(int)
    return (np.abs(img - np.asarray(rgb)) <= tol).all(-1)


def test_render_rest_and_posed(tmp_path):
    ch = cylinder_character()
    s = extract_sensors(ch, cache=False)
    out = render_sensors(ch, s, tmp_path / "rest.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size < 300_000
    green = _pixels(out, GREEN)
    H, W = green.shape
    assert int(s.valid.sum()) > 0
    # valid sensors in both panels (front on the left half, side on the right half)
    assert green[:, : W // 2].sum() > 50 and green[:, W // 2:].sum() > 50
    if not bool(s.valid.all()):
        assert _pixels(out, RED).sum() > 10  # invalid sensors are marked
    assert not _pixels(out, BLUE).any() and not _pixels(out, ORANGE).any()  # no pairs without a motion

    rot = torch.eye(3).expand(2, 22, 3, 3).clone()
    rot[1, 15] = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # raise the upper arm
    motion = Motion(ch.skeleton.offsets[0].expand(2, 3), rot)
    posed = render_sensors(ch, s, tmp_path / "posed.png", motion=motion, frame=1)
    assert posed.stat().st_size < 300_000
    blue, orange = _pixels(posed, BLUE), _pixels(posed, ORANGE)
    assert blue.shape[1] > 1.8 * W  # four panels instead of two
    # the observer's nearest (blue) and farthest (orange) pairs are drawn in the posed panels (right half)
    half = blue.shape[1] // 2
    assert blue[:, half:].sum() > 20 and orange[:, half:].sum() > 20
