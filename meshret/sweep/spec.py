"""A sweep file: its records (:class:`Sweep`, :class:`Point`, :class:`Result`) and its reading."""

from __future__ import annotations

import os
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigError

DEFAULT_COMMAND = ["${env}", "${interpreter}", "${program}", "${args}"]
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
    from ..config import shipped_file, shipped_names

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


