"""What the benchmarks share: the line that says on what machine state a run was timed, and the recipes
that exist among those asked for (a missing one is reported and skipped, not an error).

Imported as ``from _common import ...``: a benchmark runs as ``python benchmarks/bench_x.py``, so its
own folder is first on ``sys.path``.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator


def load_line() -> str:
    """``OMP_WAIT_POLICY=..., load average a, b, c``: on a shared machine the figures move with the load."""
    return (f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}, "
            f"load average {', '.join(f'{x:.1f}' for x in os.getloadavg())}")


def existing_recipes(names: Iterable[str]) -> Iterator[str]:
    """The names in ``names`` that resolve to a recipe; for each other one a ``NAME: skipped (why)`` line."""
    from meshret.config import recipe_path
    from meshret.errors import MeshretError

    for name in names:
        try:
            recipe_path(name)
        except MeshretError as exc:
            print(f"{name}: skipped ({exc})", flush=True)
            continue
        yield name
