"""``meshret plot RUN_DIR [--out PNG]``: a training run's losses and validation metrics from its CSV log
(``RUN_DIR/logs/metrics.csv``), drawn to ``RUN_DIR/training.png`` by default."""

from __future__ import annotations

from pathlib import Path


def add_arguments(p) -> None:
    p.add_argument("run", metavar="RUN_DIR", help="a run folder of meshret fit (or its logs/metrics.csv)")
    p.add_argument("--out", metavar="PNG", help="the figure (default: RUN_DIR/training.png)")


def run(args) -> int:
    from ..errors import FileFormatError
    from ..render.plots import find_metrics_csv, read_metrics_csv, save_figure, training_figure

    csv_path = find_metrics_csv(args.run)
    run_dir = csv_path.parent.parent if csv_path.parent.name == "logs" else csv_path.parent
    out = Path(args.out) if args.out else run_dir / "training.png"
    if not out.parent.is_dir():
        raise FileFormatError(out, f"the output folder {out.parent} does not exist")
    log = read_metrics_csv(csv_path)
    save_figure(training_figure(log, title=f"training run {run_dir.name}"), out)
    print(f"wrote {out} ({len(log['step'])} log rows from {csv_path})")
    return 0
