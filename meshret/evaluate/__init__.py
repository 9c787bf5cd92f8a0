"""Evaluate retargeters on a recipe's evaluation splits: the paper's Table 1 layout (appendix B).

- :mod:`.geometry`: per-character metric data (metric-layout sensors, arm/body split) and posed clips;
- :mod:`.pairs`: the metrics of one (source clip, target) pair, pooled within a split and averaged;
- :mod:`.run`: :func:`evaluate`, the rows (Source, Copy, models, ``NAME+refineN``) over the splits;
- :mod:`.report`: :func:`format_table` (terminal), :func:`to_markdown`, :func:`write_outputs`
  (JSON and Markdown, each written atomically).
"""

from .geometry import MetricGeometry, pose
from .pairs import columns, pair_metrics, pair_rows, pool_tables
from .report import format_table, to_markdown, write_outputs
from .run import EVAL_FPS, RESERVED_ROWS, evaluate, source_diagnoses

__all__ = ["MetricGeometry", "pose", "columns", "pair_metrics", "pair_rows", "pool_tables", "format_table",
           "to_markdown", "write_outputs", "EVAL_FPS", "RESERVED_ROWS", "evaluate", "source_diagnoses"]
