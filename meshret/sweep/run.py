"""Running a sweep: one process per point, the run folders they print, the summary table."""

from __future__ import annotations

import json
import math
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

from .points import make_points, validate_points, format_value
from .spec import Point, Result, Sweep

RUN_FOLDER = re.compile(r"^run folder: (.+?)\s*$")


# -- running ---------------------------------------------------------------------------------------------
def resolve_executable(cmd: list[str]) -> list[str]:
    """``meshret`` -> this environment's ``meshret`` script (or ``python -m meshret``)."""
    if not cmd or cmd[0] != "meshret":
        return list(cmd)
    beside = Path(sys.executable).parent / "meshret"
    if beside.exists():
        return [str(beside), *cmd[1:]]
    found = shutil.which("meshret")
    return [found, *cmd[1:]] if found else [sys.executable, "-m", "meshret", *cmd[1:]]


def run_point(point: Point, env: dict | None = None, cwd=None, echo=True, prefix: str = "",
              started: list | None = None) -> Result:
    """Run one point as its own process (output streamed through, each line after ``prefix``); reads
    ``<run folder>/metrics.json``. ``started``: the process is appended to it (to stop it from elsewhere)."""
    cmd = resolve_executable(point.command)
    run_dir = None
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1, env=env,
                                cwd=cwd)
    except OSError as exc:
        print(f"# sweep: cannot start {cmd[0]}: {exc}", flush=True)
        return Result(point, 127)
    if started is not None:
        started.append(proc)
    assert proc.stdout is not None
    try:
        for line in proc.stdout:
            if echo:
                sys.stdout.write(prefix + line)
                sys.stdout.flush()
            m = RUN_FOLDER.match(line)
            if m:
                run_dir = m.group(1)
        rc = proc.wait()
    except BaseException:  # interrupted (Ctrl-C, SIGTERM): do not leave the point running
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
        raise
    metrics = {}
    if run_dir:
        f = Path(run_dir) if Path(run_dir).is_absolute() or cwd is None else Path(cwd) / run_dir
        try:
            metrics = json.loads((f / "metrics.json").read_text())
        except (OSError, ValueError):
            metrics = {}
    return Result(point, rc, run_dir, metrics)


def _sigterm_exits() -> None:
    """SIGTERM raises SystemExit, so that the running point is terminated too (main thread only)."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread() and hasattr(signal, "SIGTERM"):
        def handler(signum, frame):
            raise SystemExit(128 + signum)

        if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
            signal.signal(signal.SIGTERM, handler)


def sweep_env(base: dict | None = None) -> dict:
    env = dict(os.environ if base is None else base)
    env.setdefault("WANDB_MODE", "offline")
    return env


def sort_results(results: list[Result], metric: str | None, goal: str = "minimize") -> list[Result]:
    sign = 1.0 if goal == "minimize" else -1.0

    def key(r: Result):
        v = r.value(metric)
        if r.returncode != 0:
            return (2, 0.0, r.point.index)
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return (1, 0.0, r.point.index)
        return (0, sign * v, r.point.index)

    return sorted(results, key=key)


def summary_table(sweep: Sweep, results: list[Result]) -> str:
    metric = sweep.metric or "metric"
    rows = []
    for rank, r in enumerate(sort_results(results, sweep.metric, sweep.goal), 1):
        v = r.value(sweep.metric)
        if r.returncode != 0:
            shown = f"failed (exit {r.returncode})"
        elif v is None:
            shown = "n/a"
        else:
            shown = f"{v:.6g}"
        overrides = " ".join(f"{k}={format_value(x)}" for k, x in r.point.params.items())
        rows.append((str(rank), r.point.name, overrides, shown, r.run_dir or "-"))
    header = ("#", "name", "overrides", metric, "run folder")
    w = [max([len(header[i])] + [len(row[i]) for row in rows]) for i in range(len(header))]
    fmt = lambda row: "  ".join(c.ljust(w[i]) for i, c in enumerate(row)).rstrip()  # noqa: E731
    lines = [f"== sweep {sweep.name}: {len(results)} points, {metric} ({sweep.goal}) ==", fmt(header),
             fmt(tuple("-" * x for x in w))]
    lines += [fmt(row) for row in rows]
    return "\n".join(lines)


def _run_announced(sweep: Sweep, p: Point, n_points: int, env: dict, prefix: str = "", started=None) -> Result:
    """One point with its start line before and, if it fails, its failure line after (:func:`run_point`)."""
    print(f"# sweep {sweep.name}: point {p.index + 1}/{n_points} {p.name}: {shlex.join(p.command)}", flush=True)
    r = run_point(p, env=env, prefix=prefix, started=started)
    if r.returncode != 0:
        print(f"# sweep {sweep.name}: point {p.name} failed (exit {r.returncode})", flush=True)
    return r


def _run_points_side_by_side(sweep: Sweep, points: list[Point], env: dict, jobs: int) -> list[Result]:
    """The points ``jobs`` at a time (each its own process; output lines prefixed ``[name]``), results in
    point order. Interrupted, every started point is terminated."""
    from concurrent.futures import ThreadPoolExecutor

    started: list = []
    pool = ThreadPoolExecutor(jobs)
    try:
        futures = [pool.submit(_run_announced, sweep, p, len(points), env, f"[{p.name}] ", started) for p in points]
        return [f.result() for f in futures]
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in started:
            if proc.poll() is None:
                proc.terminate()
        raise
    finally:
        pool.shutdown(wait=True)


def run_sweep(sweep: Sweep, extra=(), count: int | None = None, seed: int = 0, dry_run: bool = False,
              validate: bool = True, summary_json: str | None = None, jobs: int = 1) -> list[Result]:
    """Run (or, with ``dry_run``, print) every point in order, or ``jobs`` of them at a time (a machine
    with cores to spare: each point is its own process); print the summary table; return the results."""
    points = make_points(sweep, extra=extra, count=count, seed=seed)
    if validate:
        validate_points(points)
    if dry_run:
        for p in points:
            print(shlex.join(p.command))
        return []
    env = sweep_env()
    _sigterm_exits()
    if jobs > 1:
        results = _run_points_side_by_side(sweep, points, env, jobs)
    else:
        results = [_run_announced(sweep, p, len(points), env) for p in points]
    print()
    print(summary_table(sweep, results), flush=True)
    if summary_json:
        data = {"sweep": sweep.name, "metric": sweep.metric, "goal": sweep.goal,
                "points": [{"name": r.point.name, "params": r.point.params, "command": r.point.command,
                            "returncode": r.returncode, "run_dir": r.run_dir, "value": r.value(sweep.metric)}
                           for r in sort_results(results, sweep.metric, sweep.goal)]}
        Path(summary_json).write_text(json.dumps(data, indent=1, default=str))
    return results
