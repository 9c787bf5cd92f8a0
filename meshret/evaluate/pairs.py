"""Metrics of one (source clip, target) pair, and their pooling within a split and over the splits.

The metrics are the recipe's ``metrics:`` (registered :class:`~meshret.metrics.inputs.ClipMetric`
classes, :data:`~meshret.metrics.inputs.DEFAULT_METRICS` by default), fed one
:class:`~meshret.metrics.inputs.MetricInputs` per row. Within a split, the pairs' metric states are
merged (torchmetrics: each mean weighted by what it averages over: joint-frames, contact pairs,
frames); the ``average`` is the unweighted mean of the split values (splits without a value skipped).
A metric that no pair could feed (MSE without ground truth, every metric for Source's MSE) is None.
"""

from __future__ import annotations

import torch

from ..data.splits import SPLITS
from ..metrics.inputs import ClipMetric, MetricInputs, build_metrics, merged
from ..motion import Motion
from ..rotations import rotation_6d_to_matrix
from .geometry import MetricGeometry, Posed, pose


def columns(metrics=None) -> list[tuple[str, str, str]]:
    """(key, label, unit) of every metric of a ``metrics:`` node, in table order."""
    return [(k, m.label or k, m.unit) for k, m in build_metrics(metrics).items()]


def _inputs(posed: Posed, src: Posed, gt_joints, geometry: MetricGeometry) -> MetricInputs:
    ch = posed.character
    return MetricInputs(joints=posed.joints[None], height=torch.tensor([float(ch.height)]), fps=posed.fps,
                        joints_gt=None if gt_joints is None else gt_joints[None],
                        src_sensors=src.sensors[None], tgt_sensors=posed.sensors[None],
                        observers=geometry.hand_sensors, targets=geometry.body_sensors, valid_src=src.valid[None],
                        valid_tgt=posed.valid[None], radius_src=torch.tensor([float(src.character.arm_radius)]),
                        radius_tgt=torch.tensor([float(ch.arm_radius)]), penetration=posed.penetration[None],
                        characters=[ch], src_joints=src.joints[None], global_rotations=posed.global_rotations[None],
                        copy_global_rotations=src.global_rotations[None])  # Copy's globals are the source's


def _fed(metrics, inputs: MetricInputs) -> dict[str, ClipMetric]:
    out = build_metrics(metrics)
    for m in out.values():
        if m.accepts(inputs):
            m.feed(inputs)
    return out


def pair_metrics(source_motion: Motion, source, target, outputs: dict[str, Motion], gt: Motion | None = None, *,
                 geometry: MetricGeometry | None = None, penetration_stride: int = 2, source_posed: Posed | None = None,
                 metrics=None) -> dict[str, dict[str, ClipMetric]]:
    """The metric objects of one (source clip, target) pair, for the Source row and every output row.

    Args:
        source_motion: the source clip at 30 fps, on ``source``.
        source, target: :class:`~meshret.Character`.
        outputs: row name -> the retargeted clip on ``target`` (same frames as ``source_motion``).
        gt: the ground-truth clip on ``target`` (same frames), or None.
        geometry: the per-character metric data (a fresh ``paper`` one when omitted).
        penetration_stride: evaluate penetration on every n-th frame.
        source_posed: a precomputed :func:`~meshret.evaluate.geometry.pose` of the source (shared
            between targets).
        metrics: the recipe's ``metrics:`` node (None: the default five).

    Returns:
        ``{row: {key: ClipMetric}}``, rows ``Source`` then ``outputs`` in order.
    """
    from ..metrics import joint_positions

    geometry = geometry or MetricGeometry("paper")
    src = source_posed or pose(source, source_motion, geometry, penetration_stride)
    gt_joints = None
    if gt is not None:
        if gt.num_frames != source_motion.num_frames:
            raise ValueError(f"ground truth has {gt.num_frames} frames, the source clip {source_motion.num_frames}")
        gt_joints = joint_positions(target, rotation_6d_to_matrix(gt.rotations), gt.root)
    rows = {"Source": _fed(metrics, _inputs(src, src, None, geometry))}
    for name, motion in outputs.items():
        if motion.num_frames != source_motion.num_frames:
            raise ValueError(f"{name}: {motion.num_frames} frames retargeted from a {source_motion.num_frames}-frame clip")
        posed = pose(target, motion, geometry, penetration_stride)
        rows[name] = _fed(metrics, _inputs(posed, src, gt_joints, geometry))
    return rows


def metric_value(m: ClipMetric) -> float | None:
    """The metric's value as the table shows it (``scale ×``), or None when nothing fed it."""
    return float(m.compute()) * m.scale if m.seen() else None


def stats(row: dict[str, ClipMetric]) -> dict[str, dict]:
    """``{key: {"value": float | None, "n": int}}``: each value and what it averages over."""
    return {k: {"value": metric_value(m), "n": m.counted()} for k, m in row.items()}


def pair_rows(*args, **kwargs) -> dict[str, dict[str, dict]]:
    """:func:`pair_metrics` as plain statistics: ``{row: {key: {"value", "n"}}}`` (the JSON's per-pair records)."""
    return {r: stats(row) for r, row in pair_metrics(*args, **kwargs).items()}


def pool_tables(pairs: list[tuple[str, dict[str, dict[str, ClipMetric]]]], rows: list[str], keys: list[str],
                splits=SPLITS) -> dict:
    """Per-split and average tables from the pairs' metric objects.

    Args:
        pairs: ``(split, {row: {key: ClipMetric}})`` of every evaluated pair.
        rows, keys: the row and metric order; splits: every one gets a table (None values without pairs).

    Returns:
        ``{"splits": {split: {row: {key: value}}}, "average": {row: {key: value}}}``.
    """
    groups: dict[tuple[str, str, str], list[ClipMetric]] = {}
    for split, pair in pairs:
        for r, row in pair.items():
            for k, m in row.items():
                groups.setdefault((split, r, k), []).append(m)
    pooled = {key: merged(ms) for key, ms in groups.items()}
    out_splits = {s: {r: {k: metric_value(pooled[(s, r, k)]) if (s, r, k) in pooled else None for k in keys}
                      for r in rows} for s in splits}
    average = {}
    for r in rows:
        average[r] = {}
        for k in keys:
            vals = [out_splits[s][r][k] for s in splits if out_splits[s][r][k] is not None]
            average[r][k] = sum(vals) / len(vals) if vals else None
    return {"splits": out_splits, "average": average}
