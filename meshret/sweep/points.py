"""The points of a sweep: grid values or samples, names, and each point's command (W&B agent macros)."""

from __future__ import annotations

import itertools
import json
import math
import os
import random
import re
import sys
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from .spec import Point, Sweep

ENVVAR_MACRO = re.compile(r"\$\{envvar:([A-Za-z0-9_]*)\}")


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
    from ..config import load_recipe, split_args

    for p in points:
        args = fit_args(p.command)
        if args is None:
            continue
        recipe, _, overrides = split_args(args)
        try:
            load_recipe(recipe, overrides)
        except ConfigError as exc:
            raise ConfigError(f"sweep point {p.name} ({' '.join(args)}): {exc}") from exc


