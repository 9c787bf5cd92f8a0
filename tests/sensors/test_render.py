"""The headless sensor picture: written, small, with and without a posed frame."""

from __future__ import annotations

import torch

from meshret.motion import Motion
from meshret.sensors import extract_sensors, render_sensors
from tests.sensors.synthetic import cylinder_character


def test_render_rest_and_posed(tmp_path):
    ch = cylinder_character()
    s = extract_sensors(ch, cache=False)
    out = render_sensors(ch, s, tmp_path / "rest.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size < 300_000
    rot = torch.eye(3).expand(2, 22, 3, 3).clone()
    rot[1, 15] = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # raise the upper arm
    motion = Motion(ch.skeleton.offsets[0].expand(2, 3), rot)
    out = render_sensors(ch, s, tmp_path / "posed.png", motion=motion, frame=1)
    assert out.stat().st_size < 300_000
