"""``meshret sweep``: W&B sweep files expanded and run locally, one process per point, offline."""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from meshret import sweep as sw
from tests.test_plugins import tiny_overrides

ROOT = Path(__file__).resolve().parents[1]
ABLATIONS = ["meshret", "ablation_cls", "ablation_far", "ablation_dm", "ablation_phi", "ablation_l"]
PROXIMAL = ["proximal_100", "proximal_75", "proximal_50", "proximal_25", "proximal_0"]


def run_sweep_cli(args, tmp_path, extra_env=None, timeout=600):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("MESHRET_NO_PLUGINS", None)
    env.update(extra_env or {})
    # its own process group: on a timeout the sweep *and* its running point are killed
    proc = subprocess.Popen([sys.executable, "-m", "meshret", "sweep", *args], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        raise AssertionError(f"meshret sweep {' '.join(args)} timed out after {timeout} s:\n{out[-3000:]}\n{err[-3000:]}")
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


# -- wandb's offline run file (run-<id>.wandb): a LevelDB-style record log of protobuf Records -----------
def wandb_records(path: Path):
    """The protobuf payloads of a wandb ``.wandb`` file (W&B's datastore format: a 7-byte header, then
    32 KiB blocks of records ``crc32 (4) | length (2, LE) | type (1: full, 2: first, 3: middle, 4: last)``)."""
    data = Path(path).read_bytes()
    assert data[:4] == b":W&B", f"{path}: not a wandb datastore file"
    pos, block, buf = 7, 32768, b""
    while pos + 7 <= len(data):
        left = block - pos % block
        if left < 7:
            pos += left
            continue
        length, kind = int.from_bytes(data[pos + 4:pos + 6], "little"), data[pos + 6]
        chunk = data[pos + 7:pos + 7 + length]
        pos += 7 + length
        if kind == 1:
            yield chunk
        elif kind == 2:
            buf = chunk
        elif kind == 3:
            buf += chunk
        elif kind == 4:
            yield buf + chunk


def offline_run_info(run_dir: Path) -> dict:
    """group, name, project of the one offline wandb run under ``run_dir/wandb``."""
    from wandb.proto import wandb_internal_pb2 as pb

    (folder,) = sorted((run_dir / "wandb").glob("offline-run-*"))
    (file,) = sorted(folder.glob("run-*.wandb"))
    for payload in wandb_records(file):
        rec = pb.Record()
        rec.ParseFromString(payload)
        if rec.WhichOneof("record_type") == "run":
            return {"group": rec.run.run_group, "name": rec.run.display_name, "project": rec.run.project,
                    "id": rec.run.run_id}
    raise AssertionError(f"{file}: no run record")


def table_rows(stdout: str) -> list[list[str]]:
    """The summary table's rows (after its header and rule), split into columns."""
    lines = stdout.split("== sweep ", 1)[1].splitlines()[3:]
    import re

    return [re.split(r"\s{2,}", ln.strip()) for ln in lines if ln.strip()]


# -- fast: expansion, names, macros, sorting -------------------------------------------------------------
def test_dry_run_prints_the_six_ablation_commands(tmp_path):
    proc = run_sweep_cli(["ablations", "--dry-run", "trainer.max_steps=2"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    assert len(lines) == 6
    recipes = []
    for ln in lines:
        argv = shlex.split(ln)
        assert argv[:2] == ["meshret", "fit"]
        (recipe,) = [a.split("=", 1)[1] for a in argv if a.startswith("recipe=")]
        recipes.append(recipe)
        assert argv[-4:] == ["logger.type=wandb", "+logger.group=ablations", f"+logger.name={recipe}",
                             "trainer.max_steps=2"]
    assert recipes == ABLATIONS
    assert not list(tmp_path.iterdir())  # nothing ran


def test_load_points_names_and_macros(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("""
method: grid
metric: {name: val/contact_error, goal: maximize}
parameters:
  recipe: {values: [ablation_far, meshret]}
  field:
    parameters:
      proximal_ratio: {values: [0.0, 0.5]}
  seed: {value: 3}
program: train.py
command:
  - ${env}
  - ${interpreter}
  - ${program}
  - ${args}
  - --
  - ${args_no_hyphens}
""")
    s = sw.load_sweep(f)
    assert s.name == "s" and s.goal == "maximize" and s.metric == "val/contact_error"
    pts = sw.make_points(s, extra=["a=1"])
    assert [p.name for p in pts] == ["ablation_far-proximal_ratio0.0", "ablation_far-proximal_ratio0.5",
                                     "meshret-proximal_ratio0.0", "meshret-proximal_ratio0.5"]
    cmd = pts[0].command
    assert cmd[:3] == ["/usr/bin/env", sys.executable, "train.py"]  # as wandb agent (POSIX), this interpreter
    assert cmd[3:6] == ["--recipe=ablation_far", "--field.proximal_ratio=0.0", "--seed=3"]
    assert cmd[6:10] == ["--", "recipe=ablation_far", "field.proximal_ratio=0.0", "seed=3"]
    assert cmd[10:] == ["logger.type=wandb", "+logger.group=s", "+logger.name=ablation_far-proximal_ratio0.0", "a=1"]
    assert sw.point_name({"recipe": "ablation_far", "field.proximal_ratio": 0.0}, {"recipe", "field.proximal_ratio"}) \
        == "ablation_far-proximal_ratio0.0"


def test_random_sweep_is_seeded_and_capped(tmp_path):
    f = tmp_path / "r.yaml"
    f.write_text("""
name: rnd
method: random
run_cap: 4
parameters:
  optim.lr: {distribution: log_uniform_values, min: 1.0e-4, max: 1.0e-2}
  field.L: {distribution: int_uniform, min: 4, max: 8}
  field.proximal_ratio: {distribution: uniform, min: 0.0, max: 1.0}
  recipe: {distribution: categorical, values: [meshret, quickstart]}
command: [meshret, fit]
""")
    s = sw.load_sweep(f)
    a, b = sw.parameter_points(s, seed=1), sw.parameter_points(s, seed=1)
    assert a == b and len(a) == 4 and sw.parameter_points(s, seed=2) != a
    assert len(sw.parameter_points(s, count=2)) == 2
    for p in a:
        assert 1e-4 <= p["optim.lr"] <= 1e-2 and 4 <= p["field.L"] <= 8 and isinstance(p["field.L"], int)
        assert 0.0 <= p["field.proximal_ratio"] <= 1.0 and p["recipe"] in ("meshret", "quickstart")
    s.run_cap = None
    with pytest.raises(sw.ConfigError, match="run_cap"):
        sw.parameter_points(s)


def test_summary_sorts_by_goal_and_shows_failures():
    s = sw.Sweep(name="t", path=Path("t.yaml"), method="grid", command=[], program=None, parameters={},
                 metric="val/x", goal="minimize")
    mk = lambda i, name: sw.Point(i, {"recipe": name}, name, [])  # noqa: E731
    results = [sw.Result(mk(0, "a"), 0, "runs/a", {"val/x": 2.0}), sw.Result(mk(1, "b"), 3, None, {}),
               sw.Result(mk(2, "c"), 0, "runs/c", {"val/x": 1.0}), sw.Result(mk(3, "d"), 0, "runs/d", {})]
    rows = table_rows(sw.summary_table(s, results))
    assert [r[1] for r in rows] == ["c", "a", "d", "b"]
    assert rows[-1][3] == "failed (exit 3)" and rows[2][3] == "n/a"
    s.goal = "maximize"
    assert [r[1] for r in table_rows(sw.summary_table(s, results))] == ["a", "c", "d", "b"]


def test_a_typo_in_a_sweep_override_fails_before_running(tmp_path):
    proc = run_sweep_cli(["proximal_ratio", "--dry-run", "feild.L=3"], tmp_path)
    assert proc.returncode == 2
    assert "feild" in proc.stderr and "field" in proc.stderr


def test_jobs_below_one_is_refused_in_one_line(tmp_path):
    proc = run_sweep_cli(["proximal_ratio", "--jobs", "0", "--dry-run"], tmp_path)
    assert proc.returncode == 2
    assert "--jobs" in proc.stderr and ">= 1" in proc.stderr and "Traceback" not in proc.stderr


# -- slow: the proximal-ratio sweep, for real, on tiny data ----------------------------------------------
@pytest.mark.slow
def test_proximal_ratio_sweep_runs_five_offline_runs_in_one_group(tiny_data_root, tmp_path):
    runs = tmp_path / "runs"
    # an epoch of 2 tiny steps (max_steps=-1 lifts the tiny max_steps=2) so that validation runs and
    # writes val/contact_error, the sweep's metric
    overrides = [*tiny_overrides("proximal_100"), "trainer.max_steps=-1", f"run_dir={runs}"]
    wandb_home = tmp_path / "wandb-home"
    env = {"WANDB_MODE": "offline", "MESHRET_DATA": str(tiny_data_root), "WANDB_CONFIG_DIR": str(wandb_home),
           "WANDB_CACHE_DIR": str(wandb_home / "cache"), "WANDB_DATA_DIR": str(wandb_home / "data"),
           "WANDB_SILENT": "true"}
    summary = tmp_path / "summary.json"
    # two points at a time (each process one thread): the same table, runs and metrics as one by one
    proc = run_sweep_cli(["proximal_ratio", *overrides, "--summary-json", str(summary), "--jobs", "2"],
                         tmp_path, extra_env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert {f"[{name}] " for name in PROXIMAL} <= {line[:line.index("] ") + 2] for line in proc.stdout.splitlines()
                                                   if line.startswith("[") and "] " in line}

    # the summary table: 5 rows, one per recipe, sorted by val/contact_error ascending
    assert "== sweep proximal_ratio: 5 points, val/contact_error (minimize) ==" in proc.stdout
    rows = table_rows(proc.stdout)
    assert len(rows) == 5
    assert sorted(r[1] for r in rows) == sorted(PROXIMAL)
    values = [float(r[3]) for r in rows]
    assert values == sorted(values)
    data = json.loads(summary.read_text())
    assert [p["name"] for p in data["points"]] == [r[1] for r in rows]

    # 5 offline wandb runs, one per run folder, all in the group "proximal_ratio", named after the point
    folders = sorted(runs.iterdir())
    assert len(folders) == 5 and {str(f) for f in folders} == {r[4] for r in rows}
    infos = {f.name: offline_run_info(f) for f in folders}
    assert {i["group"] for i in infos.values()} == {"proximal_ratio"}
    assert sorted(i["name"] for i in infos.values()) == sorted(PROXIMAL)
    by_folder = {r[4]: float(r[3]) for r in rows}
    copies = set()
    for f in folders:
        assert infos[f.name]["name"] == f.name.rsplit("-", 2)[0]  # <recipe>-<date>-<time>
        metrics = json.loads((f / "metrics.json").read_text())
        # the table shows each run's own logged value
        assert metrics["val/contact_error"] == pytest.approx(by_folder[str(f)], rel=1e-5, abs=1e-9)
        copies.add(round(metrics["val/contact_error_copy"], 6))
    # the Copy row (the source rotations on the target) does not depend on the network or its field:
    # the same validation pairs give the same Copy contact error in all five runs
    assert len(copies) == 1


def test_points_side_by_side_give_what_one_by_one_gives(tmp_path, capsys):
    """Each point a tiny process that writes its own run folder and metric (the later points finish
    first): two at a time, the results come back in point order with the same return codes and metrics
    as one by one, and each point's lines carry its name."""
    import meshret.sweep.run as sr

    s = sw.Sweep(name="t", path=Path("t.yaml"), method="grid", command=[], program=None, parameters={},
                 metric="val/x", goal="minimize")
    code = ("import json, pathlib, sys, time; d = pathlib.Path(sys.argv[1]); d.mkdir(parents=True); "
            "time.sleep(float(sys.argv[3])); (d / 'metrics.json').write_text(json.dumps({'val/x': float(sys.argv[2])})); "
            "print('run folder:', d); sys.exit(int(sys.argv[2]) % 2)")

    def points(folder):
        return [sw.Point(i, {}, f"p{i}", [sys.executable, "-c", code, str(folder / f"p{i}"), str(i), str(0.3 - 0.1 * i)])
                for i in range(3)]

    one = [sr._run_announced(s, p, 3, dict(os.environ)) for p in points(tmp_path / "one")]
    two = sr._run_points_side_by_side(s, points(tmp_path / "two"), dict(os.environ), 2)
    out = capsys.readouterr().out
    assert [r.point.name for r in two] == ["p0", "p1", "p2"]
    assert [r.returncode for r in one] == [r.returncode for r in two] == [0, 1, 0]
    assert [r.metrics for r in one] == [r.metrics for r in two] == [{"val/x": float(i)} for i in range(3)]
    assert [Path(r.run_dir).name for r in two] == ["p0", "p1", "p2"]
    assert all(f"[p{i}] run folder:" in out for i in range(3))
    assert "point p1 failed (exit 1)" in out
