"""Figures where people would rather look than read: the evaluation table, a clip's per-frame
penetration, a training run's curves. matplotlib on the Agg backend (headless), written atomically.

Each ``*_figure`` function returns the :class:`matplotlib.figure.Figure` (tests read its axes, titles
and plotted data) and ``save_figure`` writes it; the ``plot_*`` helpers do both.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

#: metric key -> (axis title, y label), for the evaluation figure (others: the result's meta.columns, else the key)
METRIC_LABELS = {
    "mse": ("MSE", "cm (squared error / height)"),
    "mse_lc": ("MSE$^{lc}$ (root-relative)", "cm (squared error / height)"),
    "contact_error": ("Contact Error", "arm radii²"),
    "penetration": ("Penetration", "% of arm vertices inside"),
    "jitter": ("Jitter", "1/s² (acceleration / height)"),
}


def _figure(figsize):
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, dpi=100, layout="constrained")


def save_figure(fig, out) -> Path:
    """Write ``fig`` as a PNG (or any matplotlib format by extension), atomically."""
    from ..atomic import atomic_write

    out = Path(out)
    fmt = out.suffix.lstrip(".").lower() or "png"
    return atomic_write(out, lambda tmp: fig.savefig(tmp, format=fmt))


def _finite(v) -> bool:
    return v is not None and isinstance(v, (int, float)) and math.isfinite(v)


# ----------------------------------------------------------------------------------------------------
def evaluation_figure(result: dict, metrics: tuple[str, ...] | None = None):
    """The evaluation table as grouped bars: one panel per metric, the splits (and their average)
    along x, one bar per method (Source, Copy, models) side by side.

    Args:
        result: ``meshret evaluate``'s result (``splits: {split: {row: {metric: value}}}``,
            ``average``, ``meta.rows``).
        metrics: the metric keys to draw (default: every metric with a value).
    """
    splits = dict(result.get("splits", {}))
    if "average" in result:
        splits["Average"] = result["average"]
    rows = list(result.get("meta", {}).get("rows") or
                dict.fromkeys(r for table in splits.values() for r in table))
    if metrics is None:
        seen = dict.fromkeys(k for table in splits.values() for vals in table.values() for k, v in vals.items()
                             if _finite(v))
        metrics = tuple(k for k in METRIC_LABELS if k in seen) + tuple(k for k in seen if k not in METRIC_LABELS)
    metrics = tuple(metrics) or ("penetration",)
    cols = min(3, len(metrics))
    nrows = math.ceil(len(metrics) / cols)
    fig = _figure((4.2 * cols, 3.2 * nrows + 0.4))
    axes = fig.subplots(nrows, cols, squeeze=False).ravel()
    names = list(splits)
    x = np.arange(len(names))
    declared = {c["key"]: (c.get("label") or c["key"], c.get("unit") or "")
                for c in result.get("meta", {}).get("columns", []) if isinstance(c, dict) and "key" in c}
    width = 0.8 / max(len(rows), 1)
    colors = [f"C{i}" for i in range(len(rows))]
    for ax, key in zip(axes, metrics):
        title, unit = METRIC_LABELS.get(key) or declared.get(key) or (key, "")
        for j, row in enumerate(rows):
            vals = [splits[s].get(row, {}).get(key) for s in names]
            vals = [float(v) if _finite(v) else np.nan for v in vals]
            ax.bar(x - 0.4 + width * (j + 0.5), vals, width, label=row, color=colors[j])
        ax.set_title(title)
        ax.set_ylabel(unit)
        ax.set_xticks(x, names, rotation=20, ha="right", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    for ax in axes[len(metrics):]:
        ax.set_visible(False)
    axes[0].legend(fontsize=8)
    meta = result.get("meta", {})
    fig.suptitle("meshret evaluation" + (f": recipe {meta['recipe']}" if meta.get("recipe") else ""))
    return fig


def plot_evaluation(result: dict, out) -> Path:
    """:func:`evaluation_figure` written to ``out``."""
    return save_figure(evaluation_figure(result), out)


# ----------------------------------------------------------------------------------------------------
def penetration_figure(frames, ratio, fps: float, *, title: str = "", flag_ratio: float | None = None):
    """A clip's per-frame penetration: the share of arm vertices inside the body (%) against the frame.

    Args:
        frames: (F,) evaluated frame indices; ratio: (F,) shares 0..1; fps: the clip's frame rate.
        flag_ratio: draw the "penetrating source" threshold (a share) as a dashed line.
    """
    frames = np.asarray(frames, dtype=np.float64)
    pct = 100 * np.asarray(ratio, dtype=np.float64)
    fig = _figure((8, 3.2))
    ax = fig.subplots()
    ax.plot(frames, pct, color="C3", lw=1.5, label="arm vertices inside the body")
    ax.fill_between(frames, pct, color="C3", alpha=0.15)
    if flag_ratio is not None:
        ax.axhline(100 * flag_ratio, color="k", ls="--", lw=1, label=f"penetrating source ({100 * flag_ratio:g} %)")
    ax.set_xlabel(f"frame ({fps:g} fps)")
    ax.set_ylabel("penetration (% of arm vertices)")
    ax.set_title(title or "per-frame penetration")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    return fig


def plot_diagnosis(diag, out, title: str = "") -> Path:
    """:func:`penetration_figure` of a :class:`meshret.diagnosis.SourceDiagnosis`, written to ``out``."""
    fig = penetration_figure(diag.frames.numpy(), diag.ratio.numpy(), diag.fps, title=title,
                             flag_ratio=diag.flag_ratio)
    return save_figure(fig, out)


# ----------------------------------------------------------------------------------------------------
def read_metrics_csv(path) -> dict[str, np.ndarray]:
    """Lightning's CSV log (``runs/<name>/logs/metrics.csv``) as column -> (R,) float array (NaN where empty)."""
    from ..errors import FileFormatError

    path = Path(path)
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            rows = list(reader)
            names = reader.fieldnames or []
    except OSError as exc:
        raise FileFormatError(path, f"cannot read the training log ({exc.strerror})") from None
    if "step" not in names:
        raise FileFormatError(path, "not a Lightning CSV log: no 'step' column")

    def num(s):
        try:
            return float(s)
        except (TypeError, ValueError):
            return np.nan

    return {n: np.array([num(r.get(n)) for r in rows], dtype=np.float64) for n in names}


def _training_columns(log: dict) -> tuple[list[str], dict[str, list[tuple[str, str]]]]:
    """The loss columns (``train/NAME``; ``train/NAME/weighted`` left out) and the validation metrics:
    metric -> [(series label, column)], from ``val/METRIC`` (the average over splits),
    ``val/SPLIT/METRIC`` (one split) and ``..._copy`` (Copy's value, the reference, joined to METRIC)."""
    def has(k):
        return np.isfinite(log[k]).any()

    train = [k for k in log if k.startswith("train/") and k.count("/") == 1 and has(k)]
    val: dict[str, list[tuple[str, str]]] = {}
    for k in log:
        if not k.startswith("val/") or not has(k):
            continue
        parts = k.split("/")[1:]
        metric, split = parts[-1], ("/".join(parts[:-1]) or "average")
        copy = metric.endswith("_copy")
        metric = metric[: -len("_copy")] if copy else metric
        val.setdefault(metric, []).append((f"{split} (Copy)" if copy else split, k))
    return train, val


def training_figure(log: dict[str, np.ndarray], title: str = ""):
    """Training losses and validation metrics against the step, from Lightning's CSV log.

    One panel for the losses (``train/NAME``), one per validation metric with a line per split and
    the average (bold), Copy's value dashed (see :func:`_training_columns`). Empty columns are left out.
    """
    step = log["step"]
    train, val = _training_columns(log)
    n = 1 + len(val)
    cols = min(3, n)
    nrows = math.ceil(n / cols)
    fig = _figure((4.4 * cols, 3.0 * nrows + 0.4))
    axes = fig.subplots(nrows, cols, squeeze=False).ravel()
    ax = axes[0]
    for k in train:
        ok = np.isfinite(log[k]) & np.isfinite(step)
        ax.plot(step[ok], log[k][ok], lw=1.2, label=k.split("/", 1)[1])
    ax.set_title("training losses")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.grid(alpha=0.3)
    if train:
        ax.legend(fontsize=7)
    for ax, (metric, series) in zip(axes[1:], val.items()):
        splits = sorted({lab.replace(" (Copy)", "") for lab, _ in series})
        for label, k in series:
            ok = np.isfinite(log[k]) & np.isfinite(step)
            base = label.replace(" (Copy)", "")
            avg = base == "average"
            ax.plot(step[ok], log[k][ok], "--" if "(Copy)" in label else "-", marker="o", ms=3 if avg else 2,
                    lw=2.2 if avg else 1.0, color="k" if avg else f"C{splits.index(base) % 10}", label=label)
        ax.set_title(f"validation: {metric}")
        ax.set_xlabel("step")
        ax.set_ylabel(metric)
        ax.grid(alpha=0.3)
        if len(series) > 1:
            ax.legend(fontsize=6)
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.suptitle(title or "training run")
    return fig


def find_metrics_csv(run_dir) -> Path:
    """``RUN_DIR/logs/metrics.csv`` (or a CSV given directly)."""
    from ..errors import FileFormatError

    p = Path(run_dir)
    if p.is_file():
        return p
    for cand in (p / "logs" / "metrics.csv", p / "metrics.csv"):
        if cand.is_file():
            return cand
    raise FileFormatError(p, "no training log: expected RUN_DIR/logs/metrics.csv (meshret fit's CSV logger)")
