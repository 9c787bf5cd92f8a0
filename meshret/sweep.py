"""Local sweeps from W&B sweep files: expand the points, run each as its own process, summarise.

A sweep file is in W&B's own format (so the same file works with ``wandb sweep`` + ``wandb agent``
when a server exists)::

    name: proximal_ratio                 # optional; default: the file's stem
    method: grid                         # grid | random (bayes needs the W&B server)
    metric: {name: val/contact_error, goal: minimize}
    command: [meshret, fit, ${args_no_hyphens}]
    parameters:
      recipe: {values: [proximal_100, proximal_50, proximal_0]}
      field.L: {value: 8}                                    # a constant
      optim.lr: {distribution: log_uniform_values, min: 1.0e-4, max: 1.0e-3}   # random only
    run_cap: 10                          # random: how many points (or --count N)

Parameters are recipe keys (``recipe`` names the recipe; ``key=value`` is how ``meshret fit`` takes
them, and how ``wandb agent`` passes them through ``${args_no_hyphens}``). Nested W&B parameters
(``field: {parameters: {L: {values: [...]}}}``) are flattened to ``field.L``.

Each point's command is the file's ``command`` with the agent's macros expanded as ``wandb agent``
does (``${env}`` -> ``/usr/bin/env``, ``${interpreter}`` -> this Python, ``${program}`` -> the file's
``program``, ``${args}`` -> ``--key=value``, ``${args_no_hyphens}`` -> ``key=value``, plus
``${args_no_equals}``, ``${args_no_boolean_flags}``, ``${args_json}``, ``${args_append_hydra}``,
``${args_override_hydra}`` and ``${envvar:NAME}``), followed by ``logger.type=wandb
+logger.group=<sweep name> +logger.name=<point name>`` and the extra overrides given on the command
line. (``+`` because ``logger.type=wandb`` replaces a ``csv`` logger node, dropping its other keys.)
Runs are offline (``WANDB_MODE=offline`` unless the environment sets ``WANDB_MODE``): a local sweep
never needs a server; ``wandb sync <run>/wandb/offline-run-*`` uploads them later.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import random
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import ConfigError

DEFAULT_COMMAND = ["${env}", "${interpreter}", "${program}", "${args}"]
ENVVAR_MACRO = re.compile(r"\$\{envvar:([A-Za-z0-9_]*)\}")
RUN_FOLDER = re.compile(r"^run folder: (.+?)\s*$")
METHODS = ("grid", "random")


@dataclass
class Sweep:
    """A parsed sweep file."""

    name: str
    path: Path
    method: str
    command: list[str]
    program: str | None
    parameters: dict[str, dict]
    metric: str | None = None
    goal: str = "minimize"
    run_cap: int | None = None
    raw: dict = field(default_factory=dict)


@dataclass
class Point:
    """One point of a sweep: its parameter values, name and command."""

    index: int
    params: dict[str, Any]
    name: str
    command: list[str]


@dataclass
class Result:
    point: Point
    returncode: int
    run_dir: str | None = None
    metrics: dict = field(default_factory=dict)

    def value(self, metric: str | None):
        v = self.metrics.get(metric) if metric else None
        return v if isinstance(v, (int, float)) and not isinstance(v, bool) else None


# -- reading ---------------------------------------------------------------------------------------------
def sweep_path(name: str | os.PathLike):
    """A sweep file from a path, or the name of a shipped sweep (``meshret/sweeps/proximal_ratio.yaml``)."""
    from .config import shipped_file, shipped_names

    p = Path(name)
    if p.exists():
        return p
    q = shipped_file("sweeps", str(name))
    if q is not None:
        return q
    known = shipped_names("sweeps")
    raise ConfigError(f"sweep {str(name)!r}: no such file" + (f" (shipped sweeps: {', '.join(known)})" if known else ""))


def flatten_parameters(params: dict, prefix: str = "") -> dict[str, dict]:
    """W&B parameters, nested ``{parameters: {...}}`` nodes flattened to dotted keys."""
    out: dict[str, dict] = {}
    for key, spec in (params or {}).items():
        full = f"{prefix}{key}"
        if isinstance(spec, dict) and "parameters" in spec:
            out.update(flatten_parameters(spec["parameters"], full + "."))
        elif isinstance(spec, dict):
            out[full] = dict(spec)
        else:
            raise ConfigError(f"parameters.{full}: expected a mapping (values: [...], value: X or a distribution), "
                              f"got {spec!r}")
    return out


def load_sweep(path: str | os.PathLike) -> Sweep:
    import yaml

    p = sweep_path(path)
    try:
        raw = yaml.safe_load(p.read_text()) or {}
    except Exception as exc:
        raise ConfigError(f"{p}: not a readable YAML sweep file ({exc})") from exc
    if not isinstance(raw, dict):
        raise ConfigError(f"{p}: a sweep file is a mapping (method, metric, parameters, command)")
    method = str(raw.get("method", "grid"))
    if method not in METHODS:
        raise ConfigError(f"{p}: method: {method!r} is not supported locally (use {' or '.join(METHODS)}; "
                          "bayes needs the W&B sweep server: wandb sweep + wandb agent)")
    command = raw.get("command") or list(DEFAULT_COMMAND)
    if isinstance(command, str):
        command = shlex.split(command)
    metric = raw.get("metric") or {}
    if isinstance(metric, str):
        metric = {"name": metric}
    goal = str(metric.get("goal", "minimize"))
    if goal not in ("minimize", "maximize"):
        raise ConfigError(f"{p}: metric.goal: {goal!r}; expected minimize or maximize")
    run_cap = raw.get("run_cap")
    return Sweep(name=str(raw.get("name") or Path(p.name).stem), path=p, method=method, command=[str(c) for c in command],
                 program=raw.get("program"), parameters=flatten_parameters(raw.get("parameters") or {}),
                 metric=metric.get("name"), goal=goal, run_cap=int(run_cap) if run_cap else None, raw=raw)


# -- points ----------------------------------------------------------------------------------------------
def _kind(key: str, spec: dict) -> str:
    """The parameter's distribution, inferred as W&B does when not given."""
    if "distribution" in spec:
        return str(spec["distribution"])
    if "value" in spec:
        return "constant"
    if "values" in spec:
        return "categorical"
    if "min" in spec and "max" in spec:
        both_int = all(isinstance(spec[k], int) and not isinstance(spec[k], bool) for k in ("min", "max"))
        return "int_uniform" if both_int else "uniform"
    if "mu" in spec or "sigma" in spec:
        return "normal"
    raise ConfigError(f"parameters.{key}: give values: [...], value: X, or a distribution with min/max")


def is_fixed(spec: dict) -> bool:
    if "distribution" in spec and spec["distribution"] != "constant":
        return False
    return "value" in spec or ("values" in spec and len(spec["values"] or []) == 1)


def grid_values(key: str, spec: dict) -> list:
    kind = _kind(key, spec)
    if kind == "constant":
        return [spec["value"]]
    if kind == "categorical":
        values = list(spec.get("values") or [])
        if not values:
            raise ConfigError(f"parameters.{key}.values: empty")
        return values
    if kind == "int_uniform":
        return list(range(int(spec["min"]), int(spec["max"]) + 1))
    if kind == "q_uniform":
        q = float(spec.get("q", 1.0))
        n = int(math.floor((float(spec["max"]) - float(spec["min"])) / q + 1e-9))
        return [round(float(spec["min"]) + i * q, 10) for i in range(n + 1)]
    raise ConfigError(f"parameters.{key}: a grid sweep needs values (or value / int_uniform / q_uniform), "
                      f"not the {kind} distribution; use method: random")


def sample_value(key: str, spec: dict, rng: random.Random):
    kind = _kind(key, spec)
    lo, hi = spec.get("min"), spec.get("max")
    if kind == "constant":
        return spec["value"]
    if kind == "categorical":
        values = list(spec.get("values") or [])
        if not values:
            raise ConfigError(f"parameters.{key}.values: empty")
        probs = spec.get("probabilities")
        return rng.choices(values, weights=probs)[0] if probs else rng.choice(values)
    if kind == "uniform":
        return rng.uniform(float(lo), float(hi))
    if kind == "int_uniform":
        return rng.randint(int(lo), int(hi))
    if kind == "q_uniform":
        q = float(spec.get("q", 1.0))
        return round(round(rng.uniform(float(lo), float(hi)) / q) * q, 10)
    if kind == "log_uniform_values":
        return math.exp(rng.uniform(math.log(float(lo)), math.log(float(hi))))
    if kind == "log_uniform":  # W&B: min/max are natural logs
        return math.exp(rng.uniform(float(lo), float(hi)))
    if kind == "normal":
        return rng.gauss(float(spec.get("mu", 0.0)), float(spec.get("sigma", 1.0)))
    if kind == "log_normal":
        return math.exp(rng.gauss(float(spec.get("mu", 0.0)), float(spec.get("sigma", 1.0))))
    raise ConfigError(f"parameters.{key}.distribution: unknown distribution {kind!r} (constant, categorical, uniform, "
                      "int_uniform, q_uniform, log_uniform, log_uniform_values, normal, log_normal)")


def parameter_points(sweep: Sweep, count: int | None = None, seed: int = 0) -> list[dict[str, Any]]:
    """The parameter values of every point: the grid's product, or ``count`` (``run_cap``) random draws."""
    params = sweep.parameters
    cap = count if count is not None else sweep.run_cap
    if sweep.method == "grid":
        keys = list(params)
        grids = [grid_values(k, params[k]) for k in keys]
        pts = [dict(zip(keys, combo)) for combo in itertools.product(*grids)]
        return pts[:cap] if cap is not None else pts
    if cap is None:
        raise ConfigError(f"{sweep.path}: a random sweep needs run_cap in the file or --count N")
    rng = random.Random(seed)
    return [{k: sample_value(k, spec, rng) for k, spec in params.items()} for _ in range(int(cap))]


def format_value(v) -> str:
    """A parameter value as ``wandb agent`` writes it (``f"{value}"``)."""
    return f"{v}"


def point_name(params: dict[str, Any], varying) -> str:
    """``recipe=ablation_far, field.proximal_ratio=0.0`` -> ``ablation_far-proximal_ratio0.0``."""
    keys = [k for k in params if k in varying] or list(params)
    parts = []
    for k in keys:
        x = params[k]
        v = format_value(x)
        if isinstance(x, float) and len(v) > 10:  # sampled floats: 0.00010977018046060778 -> 0.0001098
            v = f"{x:.4g}"
        parts.append(v if k == "recipe" else f"{k.rsplit('.', 1)[-1]}{v}")
    name = "-".join(parts) or "run"
    return re.sub(r"[^A-Za-z0-9._+=-]+", "_", name).strip("_") or "run"


def expand_command(command, params: dict[str, Any], program: str | None = None) -> list[str]:
    """The command with the agent's macros expanded (as ``wandb agent`` does)."""
    flags, no_hyphens, no_equals, no_bool, hydra_add, hydra_over = [], [], [], [], [], []
    for k, v in params.items():
        flag = f"{k}={format_value(v)}"
        flags.append("--" + flag)
        no_hyphens.append(flag)
        no_equals += [f"--{k}", format_value(v)]
        hydra_add.append("+" + flag)
        hydra_over.append("++" + flag)
        if isinstance(v, bool):
            if v:
                no_bool.append("--" + k)
        else:
            no_bool.append("--" + flag)
    macros = {"args": flags, "args_no_hyphens": no_hyphens, "args_no_equals": no_equals,
              "args_no_boolean_flags": no_bool, "args_json": [json.dumps(params)], "args_append_hydra": hydra_add,
              "args_override_hydra": hydra_over, "interpreter": [sys.executable],
              "program": [program] if program else [], "env": ["/usr/bin/env"] if os.name != "nt" else []}
    out: list[str] = []
    for c in command:
        c = ENVVAR_MACRO.sub(lambda m: os.environ.get(m.group(1), m.group(1)), str(c))
        if c.startswith("${") and c.endswith("}"):
            name = c[2:-1]
            if name not in macros:
                raise ConfigError(f"command: unknown macro {c} (known: {', '.join('${' + m + '}' for m in macros)})")
            if name == "program" and not program:
                raise ConfigError("command: ${program} is used but the sweep file has no program key")
            out += macros[name]
        else:
            out.append(c)
    return out


def logger_overrides(sweep_name: str, point_name_: str) -> list[str]:
    return ["logger.type=wandb", f"+logger.group={sweep_name}", f"+logger.name={point_name_}"]


def make_points(sweep: Sweep, extra=(), count: int | None = None, seed: int = 0) -> list[Point]:
    varying = {k for k, spec in sweep.parameters.items() if not is_fixed(spec)}
    pts, seen = [], {}
    for i, params in enumerate(parameter_points(sweep, count=count, seed=seed)):
        name = point_name(params, varying)
        if name in seen:
            seen[name] += 1
            name = f"{name}-{seen[name]}"
        else:
            seen[name] = 0
        cmd = expand_command(sweep.command, params, sweep.program) + logger_overrides(sweep.name, name) + list(extra)
        pts.append(Point(index=i, params=params, name=name, command=cmd))
    return pts


def fit_args(cmd: list[str]) -> list[str] | None:
    """The arguments after ``meshret fit`` (also ``python -m meshret fit``), or None for another program."""
    for i, c in enumerate(cmd[:-1]):
        if Path(c).name == "meshret" and cmd[i + 1] == "fit":
            return list(cmd[i + 2:])
    return None


def validate_points(points: list[Point]) -> None:
    """For ``meshret fit`` commands: load every point's recipe with its overrides (fails fast on a typo)."""
    from .config import load_recipe, split_args

    for p in points:
        args = fit_args(p.command)
        if args is None:
            continue
        recipe, _, overrides = split_args(args)
        try:
            load_recipe(recipe, overrides)
        except ConfigError as exc:
            raise ConfigError(f"sweep point {p.name} ({' '.join(args)}): {exc}") from exc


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


def run_point(point: Point, env: dict | None = None, cwd=None, echo=True) -> Result:
    """Run one point as its own process (output streamed through); reads ``<run folder>/metrics.json``."""
    cmd = resolve_executable(point.command)
    run_dir = None
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1, env=env,
                                cwd=cwd)
    except OSError as exc:
        print(f"# sweep: cannot start {cmd[0]}: {exc}", flush=True)
        return Result(point, 127)
    assert proc.stdout is not None
    try:
        for line in proc.stdout:
            if echo:
                sys.stdout.write(line)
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


def run_sweep(sweep: Sweep, extra=(), count: int | None = None, seed: int = 0, dry_run: bool = False,
              validate: bool = True, summary_json: str | None = None) -> list[Result]:
    """Run (or, with ``dry_run``, print) every point in order; print the summary table; return the results."""
    points = make_points(sweep, extra=extra, count=count, seed=seed)
    if validate:
        validate_points(points)
    if dry_run:
        for p in points:
            print(shlex.join(p.command))
        return []
    env = sweep_env()
    _sigterm_exits()
    results = []
    for p in points:
        print(f"# sweep {sweep.name}: point {p.index + 1}/{len(points)} {p.name}: {shlex.join(p.command)}",
              flush=True)
        r = run_point(p, env=env)
        if r.returncode != 0:
            print(f"# sweep {sweep.name}: point {p.name} failed (exit {r.returncode})", flush=True)
        results.append(r)
    print()
    print(summary_table(sweep, results), flush=True)
    if summary_json:
        data = {"sweep": sweep.name, "metric": sweep.metric, "goal": sweep.goal,
                "points": [{"name": r.point.name, "params": r.point.params, "command": r.point.command,
                            "returncode": r.returncode, "run_dir": r.run_dir, "value": r.value(sweep.metric)}
                           for r in sort_results(results, sweep.metric, sweep.goal)]}
        Path(summary_json).write_text(json.dumps(data, indent=1, default=str))
    return results
