"""The evaluation run: Source, Copy and the models on a recipe's evaluation splits (appendix B).

For every split (UC+UM, SC+UM, UC+SM, SC+SM) the DataModule's evaluation items name (source clip,
target character) pairs; each pair is evaluated on the *whole* source clip (the window start of the
item is ignored), so long clips go through the Retargeter's windowed inference. Rows:

- ``Source``: the source clip on its own character (a reference: no MSE, zero Contact Error by
  construction, the source's own Penetration and Jitter);
- ``Copy``: the source's local rotations on the target (root scaled by the hip heights);
- every model (a name -> :class:`~meshret.retarget.Retargeter`), and ``NAME+refineN`` for the
  models in ``refine`` (``Copy+refineN`` refines from Copy).

Columns (all at 30 fps): the recipe's ``metrics:`` (:mod:`meshret.metrics.inputs`), by default:

- ``mse`` / ``mse_lc``: :func:`meshret.metrics.joint_mse` (global / root-relative) against the
  ground-truth clip of the same motion on the target, where the library has one with the same
  number of frames (procedural data: every pair); ``None`` elsewhere and for Source. Unit: cm.
- ``contact_error``: :func:`meshret.metrics.contact_error` between the source clip's posed sensors
  on the source and the row's posed sensors on the target; hand sensors (bones ``LeftHand`` and
  ``RightHand``) against body sensors (every non-arm part), with the sensors of ``metrics_layout``
  (``paper`` by default) extracted for both characters whatever layout the model uses, so rows
  are comparable. In units of arm radii squared.
- ``penetration``: :func:`meshret.metrics.penetration`, the share of arm vertices inside the rest of
  the body, averaged over frames, in percent; evaluated on every ``penetration_stride``-th frame
  (every 2nd by default) of the posed mesh to keep it fast.
- ``jitter``: :func:`meshret.metrics.jitter`, mean joint acceleration over height, 1/s².
- ``hand_cosine``, ``torso_deviation``, ``torso_deviation_max``: the posture metrics of
  :mod:`meshret.metrics.posture` (the hand vectors' cosine with the source's; the hips' and spine's
  global rotations from Copy's, degrees, mean and largest over frames). Source compares with itself
  (1 and 0), Copy's torso deviation is 0 by construction.

Aggregation (:mod:`.pairs`): within a split the pairs' metric states are merged (each pair's mean
weighted by the joint-frames, contact pairs or frames it averages over); the ``average`` is the
unweighted mean of the four split values (splits without a value skipped). A split whose pairs
have no source contact at all gets Contact Error 0 (the metric's convention).
"""

from __future__ import annotations

import time

from ..data.splits import SPLITS
from ..errors import ConfigError
from ..motion import Motion
from .geometry import MetricGeometry, pose
from .pairs import columns, pair_metrics, pool_tables, stats

EVAL_FPS = 30.0
RESERVED_ROWS = ("Source", "Copy")


# -- the evaluation -----------------------------------------------------------------------------------
def _motion(clip) -> Motion:
    return Motion(clip.root, clip.rotations, float(clip.fps), name=f"{clip.character}/{clip.motion}",
                  source=clip.source).resample(EVAL_FPS)


def _row_plan(models: dict, refine: dict[str, int]) -> list[tuple[str, object, int]]:
    """(row name, retargeter or None for Copy, refinement steps) in table order."""
    for name, model in models.items():
        if name == "Source" or (name == "Copy" and model is not None) or "+refine" in name:
            raise ConfigError(f"models: {name!r} is a reserved row name (Source, Copy, NAME+refineN)")
    for name, steps in refine.items():
        if name != "Copy" and name not in models:
            raise ConfigError(f"refine: {name!r} is neither 'Copy' nor a model (models: {', '.join(models) or 'none'})")
        if int(steps) < 0:
            raise ConfigError(f"refine.{name}: steps must be >= 0, got {steps}")
    plan = [("Copy", None, 0)]
    for name in ["Copy"] + [n for n in models if n != "Copy"]:
        model = models.get(name)
        if name != "Copy":
            plan.append((name, model, 0))  # a None model is Copy under another name
        steps = int(refine.get(name, 0) or 0)
        if steps:
            plan.append((f"{name}+refine{steps}", model, steps))
    return plan


def evaluate(recipe: dict, models: dict | None = None, refine: dict[str, int] | None = None,
             max_items_per_split: int | None = None, metrics_layout="paper", *, penetration_stride: int = 2,
             checkpoints: dict[str, str] | None = None, progress: bool = False) -> dict:
    """Evaluate Source, Copy and ``models`` on the recipe's evaluation splits.

    Args:
        recipe: a plain resolved recipe (its ``data`` node builds the DataModule).
        models: row name -> :class:`~meshret.retarget.Retargeter` (a None value: optimisation only,
            starting from Copy, so only its refine row differs from Copy).
        refine: row name (a model or ``"Copy"``) -> test-time refinement steps; adds ``NAME+refineN``.
        max_items_per_split: at most this many (source clip, target) pairs per split (default: all
            the recipe's evaluation items, ``data.val_per_split``).
        metrics_layout: the sensor layout of the Contact Error (``paper``), for every row.
        penetration_stride: penetration on every n-th frame.
        checkpoints: row name -> checkpoint path, recorded in ``meta``.
        progress: a progress bar over the pairs (stderr).

    Returns:
        ``{"splits": {split: {row: {metric: value}}}, "average": {row: {metric: value}},
        "pairs": [per-pair records], "meta": {...}}`` (plain containers; see the module docstring).
    """
    from ..progress import progress_bar

    from ..data.build import make_datamodule

    t_start = time.time()
    models = dict(models or {})
    refine = {k: int(v) for k, v in (refine or {}).items() if v}
    if penetration_stride < 1:
        raise ConfigError(f"penetration_stride: must be >= 1, got {penetration_stride}")
    if max_items_per_split is not None and max_items_per_split < 0:
        raise ConfigError(f"max_items_per_split: must be >= 0, got {max_items_per_split}")
    plan = _row_plan(models, refine)
    rows = ["Source"] + [name for name, _, _ in plan]
    dm = make_datamodule(recipe)
    dm.setup()
    lib = dm.library
    names = lib.character_names
    geometry = MetricGeometry(metrics_layout)
    todo = []
    for s in SPLITS:
        seen, items = set(), []
        for ci, _start, t in dm.val_sets[s].items:
            if (ci, t) not in seen:
                seen.add((ci, t))
                items.append((ci, t))
        if max_items_per_split is not None:
            items = items[:max_items_per_split]
        todo += [(s, ci, t) for ci, t in items]
    timing = {name: 0.0 for name in rows}
    pairs, pooled, source_cache = [], [], {}
    metrics = recipe.get("metrics")
    cols = columns(metrics)
    for s, ci, t in progress_bar(todo, desc="meshret evaluate", unit="pairs", disable=not progress):
        clip = lib.clips[ci]
        source, target = lib.characters[clip.character], lib.characters[names[t]]
        motion = _motion(clip)
        gt_clip = clip if names[t] == clip.character else lib.find(names[t], clip.motion)
        gt = _motion(gt_clip) if gt_clip is not None and gt_clip.num_frames == clip.num_frames else None
        if gt is not None and gt.num_frames != motion.num_frames:
            gt = None
        t0 = time.time()
        if ci not in source_cache:
            source_cache[ci] = pose(source, motion, geometry, penetration_stride)
        timing["Source"] += time.time() - t0
        outputs = {}
        for name, retargeter, steps in plan:
            t0 = time.time()
            r = retargeter if retargeter is not None else _copy_retargeter()
            outputs[name] = r.retarget(motion, source, target, refine=steps)
            timing[name] += time.time() - t0
        t0 = time.time()
        pair = pair_metrics(motion, source, target, outputs, gt, geometry=geometry,
                            penetration_stride=penetration_stride, source_posed=source_cache[ci], metrics=metrics)
        pooled.append((s, pair))
        metrics_time = time.time() - t0
        for name in outputs:
            timing[name] += metrics_time / max(1, len(outputs))
        pairs.append({"split": s, "source": clip.character, "motion": clip.motion, "target": names[t],
                      "frames": motion.num_frames, "has_gt": gt is not None,
                      "rows": {r: stats(row) for r, row in pair.items()}})
    tables = pool_tables(pooled, rows, [k for k, _, _ in cols])
    counts = {}
    for s in SPLITS:
        mine = [p for p in pairs if p["split"] == s]
        counts[s] = {"pairs": len(mine), "source_clips": len({(p["source"], p["motion"]) for p in mine}),
                     "with_ground_truth": sum(p["has_gt"] for p in mine),
                     "frames": sum(p["frames"] for p in mine),
                     "contact_pairs": sum(p["rows"]["Source"]["contact_error"]["n"] for p in mine)}
    sources = source_diagnoses(source_cache, lib.clips)
    meta = {
        "recipe": recipe.get("name"),
        "dataset": lib.name,
        "checkpoints": dict(checkpoints or {}),
        "rows": rows,
        "refine": refine,
        "columns": [{"key": k, "label": lab, "unit": u} for k, lab, u in cols],
        "metrics_layout": getattr(geometry.layout, "name", str(metrics_layout)),
        "penetration_stride": int(penetration_stride),
        "fps": EVAL_FPS,
        "max_items_per_split": max_items_per_split,
        "counts": counts,
        "num_pairs": len(pairs),
        "seconds": {"total": round(time.time() - t_start, 3), **{f"row/{k}": round(v, 3) for k, v in timing.items()}},
        "notes": (f"whole source clips at {EVAL_FPS:g} fps; penetration on every "
                  f"{'' if penetration_stride == 1 else _ordinal(penetration_stride) + ' '}frame; pooled within a "
                  "split, unweighted mean over splits for the average; MSE needs a ground-truth clip on the target"),
    }
    meta["penetrating_sources"] = sum(d["penetrating"] for d in sources)
    return {"splits": tables["splits"], "average": tables["average"], "pairs": pairs, "sources": sources, "meta": meta}


def source_diagnoses(source_cache: dict, clips) -> list[dict]:
    """The source diagnosis (:mod:`meshret.diagnosis`) of every evaluated source clip, from its Source row.

    Per clip: the mean and largest per-frame share of arm vertices inside the performer's own body
    (the same winding-number test, on the evaluated frames) and whether the clip is flagged as
    penetrating (mean above :data:`meshret.diagnosis.FLAG_RATIO`); ``meshret inspect CLIP --character
    C`` gives the per-frame curve, depths and sensors.
    """
    from ..diagnosis import FLAG_RATIO

    out = []
    for ci, posed in sorted(source_cache.items()):
        r = posed.penetration.double()
        mean, peak = (float(r.mean()), float(r.max())) if len(r) else (0.0, 0.0)
        out.append({"character": clips[ci].character, "motion": clips[ci].motion, "frames_evaluated": int(len(r)),
                    "mean_ratio": round(mean, 5), "max_ratio": round(peak, 5), "penetrating": mean > FLAG_RATIO})
    return out


_COPY = None


def _copy_retargeter():
    global _COPY
    if _COPY is None:
        from ..retarget import Retargeter

        _COPY = Retargeter.copy()
    return _COPY


def _ordinal(n: int) -> str:
    return f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"


