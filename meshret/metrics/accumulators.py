"""The registered accumulators (torchmetrics classes, :class:`~.inputs.ClipMetric`) of the contact,
penetration, jitter and posture metrics: ``contact_error``, ``penetration``, ``jitter``, ``hand_cosine``,
``torso_deviation`` and ``torso_deviation_max`` in :data:`meshret.registry.METRICS`.

Their math is in :mod:`.contact`, :mod:`.penetration`, :mod:`.jitter` and :mod:`.posture`, which import
no torchmetrics: the
refinement and the renderer use those functions, and importing torchmetrics (with the matplotlib and
scipy.signal it pulls) cost a ``meshret retarget --refine`` 1.5-2.4 s of its start.
"""

from __future__ import annotations

import torch

from ..registry import METRICS
from .contact import contact_distances, lost_contact_errors
from .inputs import ClipMetric, MetricInputs, PooledMean
from .jitter import jitter_values
from .penetration import BodySplit, penetration, split_body
from .posture import hand_direction_cosine_per_frame, torso_deviation


@METRICS.register("contact_error")
class ContactError(ClipMetric):
    """Contact Error accumulated over clips: sum of per-pair errors over the number of contact pairs.

    ``update(src_pos, tgt_pos, observers, targets, valid_src, valid_tgt, radius_src, radius_tgt)``
    with the arguments of :func:`contact_error`. ``compute()`` is 0 when no contact was seen;
    ``pairs`` holds the count.
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False
    needs = ("src_sensors", "tgt_sensors", "observers", "targets", "radius_src", "radius_tgt")
    label, unit = "Contact Error", "arm radii squared"
    count_state = "pairs"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.add_state("error_sum", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("pairs", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")

    def update(self, src_pos, tgt_pos, observers, targets, valid_src=None, valid_tgt=None,
               radius_src: float = 1.0, radius_tgt: float = 1.0) -> None:
        a, b = contact_distances(torch.as_tensor(src_pos).detach().cpu(), torch.as_tensor(tgt_pos).detach().cpu(),
                                 observers, targets,
                                 None if valid_src is None else torch.as_tensor(valid_src).cpu(),
                                 None if valid_tgt is None else torch.as_tensor(valid_tgt).cpu(),
                                 float(radius_src), float(radius_tgt))
        self.error_sum += lost_contact_errors(a, b).double().sum().to(self.error_sum.device)
        self.pairs += a.numel()

    def update_inputs(self, x: MetricInputs) -> None:
        """Clip by clip (each with its own radii and validity)."""
        for b in range(x.src_sensors.shape[0]):
            self.update(x.src_sensors[b], x.tgt_sensors[b], x.observers, x.targets,
                        None if x.valid_src is None else x.valid_src[b], None if x.valid_tgt is None else x.valid_tgt[b],
                        float(x.radius_src[b]), float(x.radius_tgt[b]))

    def compute(self) -> torch.Tensor:
        if self.pairs == 0:
            return torch.tensor(0.0)
        return (self.error_sum / self.pairs).float()


@METRICS.register("jitter")
class Jitter(PooledMean):
    """``update(positions, height, fps)`` with (*B, T, J, 3) global joint positions; mean over joints and frames."""

    is_differentiable = True
    higher_is_better = False
    full_state_update = False
    needs = ("joints", "height")
    label, unit = "Jitter", "1/s^2 (joint acceleration over height)"

    def __init__(self, fps: float = 30.0, **kwargs):
        super().__init__(**kwargs)
        self.fps = fps

    def update(self, positions: torch.Tensor, height, fps: float | None = None) -> None:
        self.add_values(jitter_values(torch.as_tensor(positions).detach().cpu(), torch.as_tensor(height).detach().cpu(),
                                      self.fps if fps is None else fps))

    def update_inputs(self, x: MetricInputs) -> None:
        self.update(x.joints, x.height, x.fps)


class _FrameMean(PooledMean):
    """The mean over frames of ``measure(*inputs)``, the inputs being the :class:`MetricInputs` fields
    named in ``needs`` (in that order), giving (B, T)."""

    measure = None

    def update_inputs(self, x: MetricInputs) -> None:
        self.add_values(self.measure(*(getattr(x, name) for name in self.needs)))


@METRICS.register("hand_cosine")
class HandDirectionCosine(_FrameMean):
    """:func:`hand_direction_cosine_per_frame` of the row's joints against the source clip's, mean over frames."""

    measure, needs, higher_is_better = staticmethod(hand_direction_cosine_per_frame), ("src_joints", "joints"), True
    label, unit = "Hand cos", "cosine with the source (1: same)"


@METRICS.register("torso_deviation")
class TorsoDeviation(_FrameMean):
    """:func:`torso_deviation` of the row's global rotations from Copy's, mean over frames (degrees)."""

    measure, needs = staticmethod(torso_deviation), ("global_rotations", "copy_global_rotations")
    label, unit, higher_is_better = "Torso dev", "degrees from Copy, mean over frames", False


@METRICS.register("torso_deviation_max")
class TorsoDeviationMax(ClipMetric):
    """:func:`torso_deviation` of the row's global rotations from Copy's, the largest over frames (degrees)."""

    higher_is_better = False
    full_state_update = False
    needs = ("global_rotations", "copy_global_rotations")
    label, unit = "Torso dev max", "degrees from Copy, largest frame"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.add_state("value_max", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="max")
        self.add_state("count", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")

    def update_inputs(self, x: MetricInputs) -> None:
        v = torso_deviation(x.global_rotations, x.copy_global_rotations).detach().double().cpu()
        if v.numel():
            self.value_max = torch.maximum(self.value_max, v.max().to(self.value_max.device))
        self.count += v.numel()

    def compute(self) -> torch.Tensor:
        return self.value_max.float()


@METRICS.register("penetration")
class PenetrationRatio(ClipMetric):
    """Mean over frames of the per-frame penetration ratio (paper appendix B), lower is better.

    ``update(character, posed_vertices)`` with (T, V, 3) or (B, T, V, 3) vertices posed on that
    character; the arm / body split is prepared once per character (from its rest mesh).
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False
    any_of = ("penetration", "vertices")
    label, unit, scale = "Penetration (%)", "% of arm vertices inside the body, mean over frames", 100.0
    count_state = "frames"

    def __init__(self, beta: float = 1.5, **kwargs):
        super().__init__(**kwargs)
        self.beta = beta
        self.add_state("ratio_sum", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("frames", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")
        self._splits: dict[str, BodySplit] = {}

    def _split(self, character) -> BodySplit:
        key = character.digest()
        if key not in self._splits:
            self._splits[key] = split_body(character.faces, character.parts, character.vertices)
        return self._splits[key]

    def update(self, character=None, posed_vertices: torch.Tensor | None = None, ratios=None) -> None:
        """Measure ``posed_vertices`` on ``character``, or pool per-frame ``ratios`` measured before."""
        if ratios is not None:
            r = torch.as_tensor(ratios).detach().cpu().reshape(-1)
        else:
            posed = torch.as_tensor(posed_vertices).detach().float().cpu().reshape(-1, character.num_vertices, 3)
            r = penetration(posed, character.faces, character.parts, character.arm_radius,
                            split=self._split(character), beta=self.beta).ratio
        self.ratio_sum += r.double().sum().to(self.ratio_sum.device)
        self.frames += r.shape[0]

    def update_inputs(self, x: MetricInputs) -> None:
        """Measured ratios (``x.penetration``) are pooled as they are; else ``x.vertices`` are measured."""
        if x.penetration is not None:
            self.update(ratios=x.penetration)
            return
        if x.characters is None:
            raise ValueError("penetration: posed vertices need their characters (MetricInputs.characters)")
        for character, verts in zip(x.characters, x.vertices):
            self.update(character, verts)

    def compute(self) -> torch.Tensor:
        if self.frames == 0:
            return torch.tensor(0.0)
        return (self.ratio_sum / self.frames).float()


__all__ = ["ContactError", "PenetrationRatio", "Jitter", "HandDirectionCosine", "TorsoDeviation", "TorsoDeviationMax"]
