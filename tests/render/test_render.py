"""Comparison videos, contact sheets, training clips and ``meshret render`` (small cases, headless)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
import torch
from PIL import Image

from meshret.errors import FileFormatError, InvalidValueError
from meshret.motion import Motion
from meshret.render import comparison as C
from meshret.render import contacts
from meshret.render import frames as fr
from meshret.render import video
from meshret.render.sheet import render_contact_sheet, sheet_size
from meshret.render.video import clip_frames, render_comparison
from tests.conftest import shared_path

PANEL = (120, 150)
LEFT_ARM = 15  # canonical LeftArm


def _rot(axis: str, deg: float) -> torch.Tensor:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    if axis == "y":
        return torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


#: the left arm swung forward, across and down: the hand and forearm inside the chest
INTO_CHEST = _rot("y", -150) @ _rot("z", -50)
#: the left arm down and across: the hand on the belly (hand-torso sensor contacts)
ON_BELLY = _rot("y", -130) @ _rot("z", -75)


@pytest.fixture(scope="module")
def body():
    from meshret.procedural.bodies import make_character

    torch.set_num_threads(1)
    return make_character("average")


def _motion(character, poses) -> Motion:
    """A clip with the left arm's rotation per frame (identity elsewhere), rest root."""
    T = len(poses)
    R = torch.eye(3).expand(T, 22, 3, 3).clone()
    for t, m in enumerate(poses):
        R[t, LEFT_ARM] = m
    root = character.skeleton.offsets[0].expand(T, 3).clone()
    return Motion(root, R, 30.0, name="synthetic")


def _wave(character, T=5) -> Motion:
    return _motion(character, [_rot("z", -20 * t) for t in range(T)])


def _red(img: np.ndarray) -> np.ndarray:
    img = img.astype(int)
    return (img[..., 0] > 120) & (img[..., 1] < 70) & (img[..., 2] < 70)


def _orange(img: np.ndarray) -> np.ndarray:
    img = img.astype(int)
    return (img[..., 0] > 200) & (np.abs(img[..., 1] - 140) < 30) & (img[..., 2] < 50)


def _green(img: np.ndarray) -> np.ndarray:
    img = img.astype(int)
    return (img[..., 1] > 140) & (img[..., 0] < 60) & (img[..., 2] < 110)


def test_gif_frame_count_and_size(body, tmp_path):
    m = _wave(body)
    stats: dict = {}
    out = render_comparison(body, m, body, m, tmp_path / "wave.gif", panel=PANEL, stats=stats)
    assert out == tmp_path / "wave.gif" and out.exists()
    with Image.open(out) as im:
        assert im.n_frames == 5
        assert im.size == (2 * PANEL[0], PANEL[1])
    import imageio.v3 as iio

    frames = iio.imread(out, index=None)
    assert frames.shape[:3] == (5, PANEL[1], 2 * PANEL[0])
    assert stats["frames"] == 5 and stats["render_ms_per_frame"] > 0
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp file left


def test_max_frames_subsamples(body, tmp_path):
    m = _wave(body, T=9)
    out = render_comparison(body, m, body, m, tmp_path / "sub.gif", max_frames=3, highlight=False, panel=PANEL)
    with Image.open(out) as im:
        assert im.n_frames == 3


def test_contact_sheet_size(body, tmp_path):
    m = _wave(body, T=6)
    stats: dict = {}
    out = render_contact_sheet(body, m, body, m, tmp_path / "sheet.png", n=3, panel=PANEL, title="t", stats=stats)
    assert stats["frames"] == 3
    with Image.open(out) as im:
        assert im.format == "PNG"
        assert im.size == sheet_size(3, PANEL, "t", True)
        assert im.size[0] >= 3 * PANEL[0] and im.size[1] >= 2 * PANEL[1]


def test_penetrating_arm_is_red(body):
    """A hand pushed into the chest turns red; the rest pose has no red at all."""
    m = _motion(body, [torch.eye(3), INTO_CHEST])
    from meshret.metrics.penetration import penetration
    from meshret.metrics.posing import pose_motion

    ratio = penetration(pose_motion(body, m), body.faces, body.parts).ratio
    assert ratio[0] == 0 and ratio[1] > 0.1
    frames = clip_frames(body, m.rotations, m.root, body, m.rotations, m.root, max_frames=4, height=200)
    assert frames.dtype == np.uint8 and frames.shape == (2, 200, 320, 3)
    red = _red(frames).reshape(2, -1).sum(1)
    assert red[0] == 0
    assert red[1] > 200, red


def test_lost_contact_dots(body, tmp_path):
    """Hand on the belly in the source, the arm back in the T-pose on the target: orange dots on the
    target, green dots on the source."""
    src = _motion(body, [ON_BELLY])
    tgt = _motion(body, [torch.eye(3)])
    comp = C.prepare_comparison(body, src, body, tgt)
    assert comp.in_contact.sum() >= 5 and (comp.lost == comp.in_contact).all()  # every contact is lost
    assert comp.target.ratio[0] == 0
    with video.ComparisonRenderer(comp, (240, 300), legend=False) as r:
        img = r.frame(0)
    Image.fromarray(img).save(tmp_path / "lost.png")
    left, right = img[:, :240], img[:, 240:]
    assert _orange(right).sum() > 20 and _orange(left).sum() == 0
    assert _green(left).sum() > 20 and _green(right).sum() == 0


def test_lost_contacts_rule():
    """Contact below 2 radii in the source; lost when the target pair grew by more than half a radius."""
    src = torch.tensor([[[0.0, 0, 0], [1.0, 0, 0], [5.0, 0, 0]]])  # hand 0, body 1 (contact), body 2 (far)
    far = torch.tensor([[[0.0, 0, 0], [3.2, 0, 0], [5.0, 0, 0]]])  # the pair grew from 1 to 1.6 radii (R=2)
    near = torch.tensor([[[0.0, 0, 0], [2.8, 0, 0], [5.0, 0, 0]]])  # 1 -> 1.4 radii: kept
    valid = torch.ones(3, dtype=torch.bool)
    c, lost, partner = contacts.lost_contacts(src, far, [0], [1, 2], valid, 1.0, 2.0)
    assert c[0, 0] and lost[0, 0] and partner[0, 0] == 1
    _, lost, partner = contacts.lost_contacts(src, near, [0], [1, 2], valid, 1.0, 2.0)
    assert not lost[0, 0] and partner[0, 0] == -1
    _, lost, _ = contacts.lost_contacts(src, far, [0], [1, 2], torch.tensor([True, False, True]), 1.0, 2.0)
    assert not lost.any()  # an invalid sensor makes no pair


def test_frame_selection_and_parsing():
    assert fr.select_frames(10).tolist() == list(range(10))
    assert fr.select_frames(100, None, 5).tolist() == [0, 25, 50, 74, 99]
    assert fr.select_frames(10, slice(2, 8, 2)).tolist() == [2, 4, 6]
    assert fr.select_frames(10, [-1, 3]).tolist() == [9, 3]
    assert fr.select_frames(10, 3).tolist() == [0, 4, 9]
    with pytest.raises(InvalidValueError):
        fr.select_frames(10, [10])
    assert fr.parse_frames("0:3") == slice(0, 3) and fr.parse_frames("1,5") == [1, 5] and fr.parse_frames("4") == 4
    with pytest.raises(InvalidValueError):
        fr.parse_frames("a:b")
    q = torch.zeros(1, 4, 22, 6)
    q[..., 0] = q[..., 4] = 1.0  # identity in 6D
    R, root, fps = fr.as_clip((q, torch.zeros(1, 4, 3)))  # a leading batch of one is dropped
    assert R.shape == (4, 22, 3, 3) and root.shape == (4, 3) and fps == 30.0
    assert torch.allclose(R, torch.eye(3).expand(4, 22, 3, 3))
    scores = np.zeros(100)
    scores[[10, 12, 60]] = [5, 4, 3]
    assert fr.pick_frames(scores, 2).tolist() == [10, 60]  # 12 is too close to 10
    assert len(fr.pick_frames(np.zeros(4), 6)) == 4


def test_missing_folder_and_bad_extension_write_nothing(body, tmp_path):
    m = _wave(body, T=2)
    with pytest.raises(FileFormatError):
        render_comparison(body, m, body, m, tmp_path / "missing" / "x.gif")
    with pytest.raises(FileFormatError):
        render_contact_sheet(body, m, body, m, tmp_path / "missing" / "x.png")
    with pytest.raises(FileFormatError):
        render_comparison(body, m, body, m, tmp_path / "x.avi")
    assert list(tmp_path.iterdir()) == []


def test_mp4_or_gif_fallback(body, tmp_path, monkeypatch):
    m = _wave(body, T=3)
    if video.ffmpeg_available():
        out = render_comparison(body, m, body, m, tmp_path / "a.mp4", panel=PANEL, highlight=False)
        import imageio.v3 as iio

        assert out.suffix == ".mp4" and iio.imread(out, index=None).shape[0] == 3
    monkeypatch.setattr(video, "ffmpeg_available", lambda: False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = render_comparison(body, m, body, m, tmp_path / "b.mp4", panel=PANEL, highlight=False)
    assert out == tmp_path / "b.gif" and out.exists() and not (tmp_path / "b.mp4").exists()
    assert any("GIF" in str(w.message) for w in caught)


def _write_npz(character, path):
    """An R2ET-style .npz of a generated character (vertices relative to the rest hips)."""
    from meshret.skeleton import CANONICAL_JOINTS

    off = character.skeleton.offsets.numpy()
    np.savez(path, rest_vertices=character.vertices.numpy() - off[0], rest_faces=character.faces.numpy(),
             skinning_weights=character.weights.numpy(), joint_names=np.array(CANONICAL_JOINTS), skeleton=off)


def test_cli_render(body, tmp_path, capsys):
    from meshret.retarget import write_motion

    _write_npz(body, tmp_path / "body.npz")
    write_motion(tmp_path / "clip.bvh", _wave(body, T=4), body)
    env = dict(os.environ, OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    env.pop("DISPLAY", None)
    base = [sys.executable, "-m", "meshret", "render", "--motion", str(tmp_path / "clip.bvh"), "--source",
            str(tmp_path / "body.npz"), "--target", str(tmp_path / "body.npz")]
    r = subprocess.run(base + ["--ckpt", "none", "--out", str(tmp_path / "o.gif"), "--sheet", str(tmp_path / "s.png"),
                               "--frames", "0:3", "--sheet-frames", "2"], capture_output=True, text=True, env=env,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    with Image.open(tmp_path / "o.gif") as im:
        assert im.n_frames == 3
    with Image.open(tmp_path / "s.png") as im:
        assert im.size == sheet_size(2)
    from meshret.cli.main import main

    rc = main(base[3:] + ["--retargeted", str(tmp_path / "clip.bvh"), "--out", str(tmp_path / "no" / "o.gif")])
    assert rc == 2 and "does not exist" in capsys.readouterr().err
    assert not (tmp_path / "no").exists()


@pytest.mark.shared
def test_real_pair_three_frames(tmp_path):
    import meshret
    from meshret.retarget import Retargeter

    src = meshret.load_character(shared_path("mixamo", "characters", "Mousey.npz"))
    tgt = meshret.load_character(shared_path("mixamo", "characters", "Warrok_W_Kurniawan.npz"))
    m = meshret.load_motion(shared_path("mixamo", "motions", "Mousey", "Angry.bvh")).slice(0, 200)
    out = Retargeter.copy().retarget(m, src, tgt)
    stats: dict = {}
    path = render_comparison(src, m, tgt, out, tmp_path / "real.gif", frames=[60, 120, 180], stats=stats)
    with Image.open(path) as im:
        assert im.n_frames == 3 and im.size == (2 * video.DEFAULT_PANEL[0], video.DEFAULT_PANEL[1])
    print(f"Mousey -> Warrok: {stats['render_ms_per_frame']:.0f} ms per rendered frame (two panels)")


def test_cli_sheet_beside_copy(body, tmp_path, capsys):
    """``--beside-copy`` adds a Copy row between the source and the retargeting, on the same frames;
    without ``--sheet`` it is refused before any work."""
    from meshret.cli.main import main
    from meshret.retarget import write_motion

    _write_npz(body, tmp_path / "body.npz")
    write_motion(tmp_path / "clip.bvh", _wave(body, T=4), body)
    base = ["render", "--motion", str(tmp_path / "clip.bvh"), "--source", str(tmp_path / "body.npz"), "--target",
            str(tmp_path / "body.npz")]
    assert main(base + ["--beside-copy", "--sheet", str(tmp_path / "s.png"), "--frames", "0,2"]) == 0
    with Image.open(tmp_path / "s.png") as im:
        assert im.size == sheet_size(2, rows=3)
        rgb = np.asarray(im.convert("RGB"))
    H = rgb.shape[0]
    assert (rgb[: H // 3] < 250).any() and (rgb[H // 3: 2 * H // 3] < 250).any()  # both upper rows drawn
    capsys.readouterr()
    assert main(base + ["--beside-copy", "--out", str(tmp_path / "o.gif")]) == 2
    assert "--beside-copy" in capsys.readouterr().err and not (tmp_path / "o.gif").exists()
