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

Parts: :mod:`.spec` (the file and its records), :mod:`.points` (values, names, commands),
:mod:`.run` (one process per point, the summary).
"""

from ..errors import ConfigError
from .points import (expand_command, fit_args, format_value, grid_values, is_fixed, logger_overrides, make_points,
                     parameter_points, point_name, sample_value, validate_points)
from .run import resolve_executable, run_point, run_sweep, sort_results, summary_table, sweep_env
from .spec import DEFAULT_COMMAND, METHODS, Point, Result, Sweep, flatten_parameters, load_sweep, sweep_path

__all__ = ["ConfigError", "expand_command", "fit_args", "format_value", "grid_values", "is_fixed", "logger_overrides",
           "make_points", "parameter_points", "point_name", "sample_value", "validate_points", "resolve_executable",
           "run_point", "run_sweep", "sort_results", "summary_table", "sweep_env", "DEFAULT_COMMAND", "METHODS",
           "Point", "Result", "Sweep", "flatten_parameters", "load_sweep", "sweep_path"]
