"""One metrics vocabulary: what a retargeted clip offers the metrics, and the metrics a recipe names.

The task's validation and ``meshret evaluate`` both describe a retargeted batch of clips as a
:class:`MetricInputs` and feed it to the registered metrics (:data:`meshret.registry.METRICS`) that the
recipe's ``metrics:`` node names, through :meth:`ClipMetric.feed`. A metric states the
inputs it ``needs``; a caller that cannot provide them (validation has no posed meshes, a clip
without ground truth has no ``joints_gt``) leaves the metric out for that batch. A plugin metric
registered in ``METRICS`` (a :class:`ClipMetric` subclass) reaches both places.

Every metric here is a pooled mean: a sum state and a count state, both reduced by summing across
processes, so a mean over DDP ranks is weighted by what each rank saw.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import torch
from torchmetrics import Metric

from ..errors import ConfigError
from ..registry import METRICS

#: The metrics of a recipe without a ``metrics:`` node (the paper's Table 1 columns, plus Jitter and the
#: posture metrics of :mod:`meshret.metrics.posture`).
DEFAULT_METRICS: tuple[str, ...] = ("mse", "mse_lc", "contact_error", "penetration", "jitter", "hand_cosine",
                                    "torso_deviation", "torso_deviation_max")


@dataclass
class MetricInputs:
    """A batch of B retargeted clips on their targets, with what the metrics read (cm, Y up).

    Attributes:
        joints: (B, T, J, 3) joint positions of the retargeted clips.
        height: (B,) target heights, cm.
        fps: frame rate of the clips.
        joints_gt: (B, T, J, 3) ground-truth joint positions on the target, or None.
        has_gt: (B,) bool, the clips ``joints_gt`` holds truth for (all when None).
        src_sensors, tgt_sensors: (B, T, S, 3) posed sensor points of the source clip on the source
            and of the retargeted clip on the target.
        observers, targets: (K,) hand and (L,) body sensor indices of the Contact Error.
        valid_src, valid_tgt: (B, S) bool sensor validity on the source and the target.
        radius_src, radius_tgt: (B,) arm radii, cm.
        vertices: (B, T', V, 3) posed target meshes (any frame subset), or None.
        characters: B target :class:`~meshret.Character` (for the meshes' faces and parts).
        penetration: (B, T') per-frame penetration ratios when already measured, or None.
        src_joints: (B, T, J, 3) joint positions of the source clip on the source character, or None.
        global_rotations: (B, T, J, 3, 3) global joint rotations of the retargeted clips, or None.
        copy_global_rotations: (B, T, J, 3, 3) global rotations of Copy (the source's local rotations;
            globals do not depend on the bone lengths, so the source clip's own), or None.
    """

    joints: torch.Tensor
    height: torch.Tensor
    fps: float = 30.0
    joints_gt: torch.Tensor | None = None
    has_gt: torch.Tensor | None = None
    src_sensors: torch.Tensor | None = None
    tgt_sensors: torch.Tensor | None = None
    observers: torch.Tensor | None = None
    targets: torch.Tensor | None = None
    valid_src: torch.Tensor | None = None
    valid_tgt: torch.Tensor | None = None
    radius_src: torch.Tensor | None = None
    radius_tgt: torch.Tensor | None = None
    vertices: torch.Tensor | None = None
    characters: list | None = None
    penetration: torch.Tensor | None = None
    src_joints: torch.Tensor | None = None
    global_rotations: torch.Tensor | None = None
    copy_global_rotations: torch.Tensor | None = None

    def provides(self) -> set[str]:
        """The names of the inputs that are present."""
        return {f.name for f in fields(self) if getattr(self, f.name) is not None}


class ClipMetric(Metric):
    """A registered metric: a pooled mean over :class:`MetricInputs` updates.

    Subclasses set ``needs`` (the :class:`MetricInputs` fields they read; ``any_of`` for
    alternatives), ``label`` and ``unit`` (the evaluation table's column), ``scale`` (the table shows
    ``scale × value``), ``count_state`` (the state holding what the mean is over), and implement
    :meth:`update_inputs`.
    """

    needs: tuple[str, ...] = ()
    any_of: tuple[str, ...] = ()
    label: str = ""
    unit: str = ""
    scale: float = 1.0
    count_state: str = "count"
    full_state_update = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.add_state("inputs_seen", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")

    def update(self, inputs: MetricInputs) -> None:
        """The default update: one :class:`MetricInputs` (the built-in metrics keep their own signatures)."""
        self.update_inputs(inputs)

    def feed(self, inputs: MetricInputs) -> None:
        """:meth:`update_inputs` (through the counted ``update`` where that is the default one), counted
        in ``inputs_seen`` (a metric never fed has no value)."""
        if type(self).update is ClipMetric.update:
            self.update(inputs)
        else:
            self.update_inputs(inputs)
        self.inputs_seen += 1

    def seen(self) -> int:
        """How many batches fed this metric, summed across processes."""
        with self.sync_context(should_sync=True, should_unsync=True):
            return int(self.inputs_seen)

    def accepts(self, inputs: MetricInputs | set[str]) -> bool:
        """Whether ``inputs`` (or a set of :class:`MetricInputs` field names) carry what this metric needs."""
        have = inputs if isinstance(inputs, (set, frozenset)) else inputs.provides()
        return set(self.needs) <= have and (not self.any_of or bool(set(self.any_of) & have))

    def update_inputs(self, inputs: MetricInputs) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def counted(self) -> int:
        """What the mean is over (joint-frames, contact pairs, frames), summed across processes."""
        with self.sync_context(should_sync=True, should_unsync=True):
            return int(getattr(self, self.count_state))


class PooledMean(ClipMetric):
    """A :class:`ClipMetric` whose value is the mean of every value added (:meth:`add_values`): a float64
    sum and a count, both summed across processes."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.add_state("value_sum", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")

    def add_values(self, values: torch.Tensor) -> None:
        """Add every element of ``values`` (any shape) to the mean."""
        v = torch.as_tensor(values).detach().double().cpu()
        self.value_sum += v.sum().to(self.value_sum.device)
        self.count += v.numel()

    def compute(self) -> torch.Tensor:
        if self.count == 0:
            return torch.tensor(0.0)
        return (self.value_sum / self.count).float()


def merged(metrics) -> Metric:
    """A new metric holding the pooled states of ``metrics`` (one class, non-empty): their sums summed.

    (torchmetrics' ``merge_state`` leaves the update count at 0; it is carried over so that
    ``compute`` does not warn about a metric that was never updated.)
    """
    metrics = list(metrics)
    out = metrics[0].clone()
    out.reset()
    for m in metrics:
        out.merge_state(m)
        out._update_count += m.update_count
    return out


def metric_names(node: Any) -> list[tuple[str, dict]]:
    """``(key, {type: NAME, ...})`` of every metric of a recipe ``metrics:`` node (a list of names or
    ``{type: NAME, name: KEY, **kwargs}`` nodes); None gives :data:`DEFAULT_METRICS`."""
    if node is None:
        node = list(DEFAULT_METRICS)
    if isinstance(node, (str, dict)) or not hasattr(node, "__iter__"):
        raise ConfigError(f"metrics: expected a list of metric names or {{type: NAME, ...}} nodes, got {node!r}")
    out, seen = [], set()
    for i, item in enumerate(node):
        spec = {"type": item} if isinstance(item, str) else dict(item) if isinstance(item, dict) else None
        if spec is None or "type" not in spec:
            raise ConfigError(f"metrics.{i}: expected a metric name or {{type: NAME, ...}}, got {item!r}")
        key = str(spec.pop("name", spec["type"]))
        if key in seen:
            raise ConfigError(f"metrics.{i}: metric {key!r} named twice (give one a name: KEY)")
        seen.add(key)
        out.append((key, spec))
    return out


def build_metrics(node: Any, path: str = "metrics") -> dict[str, ClipMetric]:
    """Fresh metric objects, key -> :class:`ClipMetric`, from a recipe's ``metrics:`` node."""
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(node, (DictConfig, ListConfig)):
        node = OmegaConf.to_container(node, resolve=True)
    out = {}
    for i, (key, spec) in enumerate(metric_names(node)):
        m = METRICS.build(spec, path=f"{path}.{i}")
        if not isinstance(m, ClipMetric):
            raise ConfigError(f"{path}.{i}: metric {spec['type']!r} is not a meshret.metrics.ClipMetric "
                              "(it needs update_inputs and needs)")
        out[key] = m
    return out
