"""Figures of meshret.render.plots and the commands that write them: non-blank, labelled, and the
plotted data equal to the input."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
from PIL import Image

from meshret.render import plots
from tests.conftest import shared_path

RESULT = {
    "meta": {"recipe": "quickstart", "rows": ["Source", "Copy", "MeshRet"]},
    "splits": {
        "seen_char/seen_motion": {"Source": {"penetration": 3.0, "contact_error": 0.0, "mse": None},
                                  "Copy": {"penetration": 9.5, "contact_error": 1.25, "mse": 4.0},
                                  "MeshRet": {"penetration": 4.5, "contact_error": 0.5, "mse": 2.0}},
        "unseen_char/unseen_motion": {"Source": {"penetration": 2.0, "contact_error": 0.0, "mse": None},
                                      "Copy": {"penetration": 12.0, "contact_error": 2.0, "mse": 6.0},
                                      "MeshRet": {"penetration": 6.0, "contact_error": 0.75, "mse": 3.0}},
    },
    "average": {"Source": {"penetration": 2.5, "contact_error": 0.0, "mse": None},
                "Copy": {"penetration": 10.75, "contact_error": 1.625, "mse": 5.0},
                "MeshRet": {"penetration": 5.25, "contact_error": 0.625, "mse": 2.5}},
}


def _png_ink(path) -> float:
    """Share of pixels that are not (near) white."""
    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    return float((img.min(-1) < 235).mean())


def test_evaluation_figure_bars_equal_the_table(tmp_path):
    fig = plots.evaluation_figure(RESULT)
    axes = [ax for ax in fig.axes if ax.get_visible()]
    titles = [ax.get_title() for ax in axes]
    assert titles == ["MSE", "Contact Error", "Penetration"]
    assert all(ax.get_ylabel() for ax in axes)
    splits = ["seen_char/seen_motion", "unseen_char/unseen_motion", "Average"]
    for ax, key in zip(axes, ["mse", "contact_error", "penetration"]):
        assert [t.get_text() for t in ax.get_xticklabels()] == splits
        bars = {c.get_label(): [p.get_height() for p in c.patches] for c in ax.containers}
        assert list(bars) == RESULT["meta"]["rows"]
        for row, heights in bars.items():
            want = [(RESULT["splits"].get(s) or RESULT["average"])[row][key] if s != "Average"
                    else RESULT["average"][row][key] for s in splits]
            want = [np.nan if v is None else v for v in want]
            np.testing.assert_allclose(heights, want)
    out = plots.plot_evaluation(RESULT, tmp_path / "evaluation.png")
    assert _png_ink(out) > 0.03


def test_penetration_figure_plots_the_curve(tmp_path):
    frames = np.arange(0, 40, 2)
    ratio = np.clip(np.sin(frames / 7.0), 0, None) * 0.3
    fig = plots.penetration_figure(frames, ratio, 30.0, title="Angry on Mousey", flag_ratio=0.02)
    ax = fig.axes[0]
    assert ax.get_title() == "Angry on Mousey" and "frame" in ax.get_xlabel() and "%" in ax.get_ylabel()
    x, y = ax.lines[0].get_data()
    np.testing.assert_allclose(x, frames)
    np.testing.assert_allclose(y, 100 * ratio)
    assert ax.lines[1].get_ydata()[0] == pytest.approx(2.0)  # the 2 % flag line
    out = plots.save_figure(fig, tmp_path / "pen.png")
    assert _png_ink(out) > 0.02


def test_diagnosis_plot_of_a_procedural_clip(tmp_path):
    """plot_diagnosis draws meshret.diagnosis's own per-frame ratios."""
    import math

    from meshret.procedural.bodies import make_character
    from meshret.diagnosis import diagnose
    from meshret.motion import Motion

    torch.set_num_threads(1)
    ch = make_character("average", resolution=60)
    T = 6
    R = torch.eye(3).expand(T, 22, 3, 3).clone()
    for t in range(T):
        a = math.radians(-150 * t / (T - 1))
        R[t, 15] = torch.tensor([[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0.0, math.cos(a)]])
    diag = diagnose(ch, Motion(ch.skeleton.offsets[0].expand(T, 3).clone(), R, 30.0, name="swing"), step=1)
    out = plots.plot_diagnosis(diag, tmp_path / "d.png", title="swing")
    assert _png_ink(out) > 0.02
    fig = plots.penetration_figure(diag.frames.numpy(), diag.ratio.numpy(), diag.fps)
    np.testing.assert_allclose(fig.axes[0].lines[0].get_ydata(), 100 * diag.ratio.numpy())


CSV = """epoch,step,train/loss,train/rec,train/rec/weighted,train/dmi,val/contact_error,val/contact_error_copy,\
val/SC+SM/contact_error,val/penetration
0,9,2.5,1.0,1.0,0.5,,,,
0,19,2.0,0.8,0.8,0.4,,,,
0,19,,,,,0.75,1.5,0.25,12.5
1,29,1.5,0.6,0.6,0.3,,,,
1,39,1.25,0.5,0.5,0.25,,,,
1,39,,,,,0.5,1.5,0.125,9.0
"""


def _run_dir(tmp_path):
    run = tmp_path / "quickstart-1"
    (run / "logs").mkdir(parents=True)
    (run / "logs" / "metrics.csv").write_text(CSV)
    return run


def test_training_figure_plots_the_log(tmp_path):
    log = plots.read_metrics_csv(_run_dir(tmp_path) / "logs" / "metrics.csv")
    fig = plots.training_figure(log, title="run")
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in axes] == ["training losses", "validation: contact_error",
                                               "validation: penetration"]
    assert all(ax.get_xlabel() == "step" and ax.get_ylabel() for ax in axes)
    lines = {ln.get_label(): ln.get_data() for ln in axes[0].lines}
    assert list(lines) == ["loss", "rec", "dmi"]
    np.testing.assert_allclose(lines["loss"][0], [9, 19, 29, 39])
    np.testing.assert_allclose(lines["rec"][1], [1.0, 0.8, 0.6, 0.5])
    contact = {ln.get_label(): ln.get_data() for ln in axes[1].lines}
    assert set(contact) == {"average", "average (Copy)", "SC+SM"}  # weighted losses and empty cells left out
    np.testing.assert_allclose(contact["average"], [[19, 39], [0.75, 0.5]])
    np.testing.assert_allclose(contact["average (Copy)"][1], [1.5, 1.5])
    np.testing.assert_allclose(contact["SC+SM"][1], [0.25, 0.125])
    assert axes[1].lines[[ln.get_label() for ln in axes[1].lines].index("average (Copy)")].get_linestyle() == "--"
    np.testing.assert_allclose(axes[2].lines[0].get_ydata(), [12.5, 9.0])


def _meshret(*args, **kw):
    return subprocess.run([sys.executable, "-m", "meshret", *map(str, args)], capture_output=True, text=True,
                          timeout=600, **kw)


def test_cli_plot_writes_the_figure(tmp_path):
    run = _run_dir(tmp_path)
    r = _meshret("plot", run)
    assert r.returncode == 0, r.stderr
    assert (run / "training.png").is_file() and _png_ink(run / "training.png") > 0.03
    r = _meshret("plot", tmp_path / "nowhere")
    assert r.returncode == 2 and "metrics.csv" in r.stderr and "Traceback" not in r.stderr
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    r = _meshret("plot", tmp_path / "bad.csv")
    assert r.returncode == 2 and "bad.csv" in r.stderr and "'step'" in r.stderr


def test_cli_inspect_plot_on_a_real_clip(tmp_path):
    clip = shared_path("mixamo", "motions", "Mousey", "Angry.bvh")
    ch = shared_path("mixamo", "characters", "Mousey.npz")
    out = tmp_path / "angry.png"
    r = _meshret("inspect", clip, "--character", ch, "--step", 60, "--plot", out, "--json", tmp_path / "d.json")
    assert r.returncode == 0, r.stderr
    assert f"wrote {out}" in r.stdout and _png_ink(out) > 0.02
    r = _meshret("inspect", clip, "--plot", out)
    assert r.returncode == 2 and "--character" in r.stderr
