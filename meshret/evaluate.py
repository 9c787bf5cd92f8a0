"""Evaluate retargeters on a recipe's evaluation splits: the paper's Table 1 layout (appendix B).

For every split (UC+UM, SC+UM, UC+SM, SC+SM) the DataModule's evaluation items name (source clip,
target character) pairs; each pair is evaluated on the *whole* source clip (the window start of the
item is ignored), so long clips go through the Retargeter's windowed inference. Rows:

- ``Source``: the source clip on its own character (a reference: no MSE, zero Contact Error by
  construction, the source's own Penetration and Jitter);
- ``Copy``: the source's local rotations on the target (root scaled by the hip heights);
- every model (a name -> :class:`~meshret.retarget.Retargeter`), and ``NAME+refineN`` for the
  models in ``refine`` (``Copy+refineN`` refines from Copy).

Columns (all at 30 fps):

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

Aggregation: within a split the per-pair statistics are pooled (each pair's mean weighted by the
number of joint-frames, contact pairs or frames it averages over, as the torchmetrics classes do);
the ``average`` is the unweighted mean of the four split values (splits without a value skipped).
A split whose pairs have no source contact at all gets Contact Error 0 (the metric's convention).

Outputs: :func:`format_table` (terminal), :func:`to_markdown`, and :func:`write_outputs` (JSON and
Markdown, each written atomically).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from .data.splits import SPLITS
from .errors import ConfigError
from .motion import Motion
from .rotations import rotation_6d_to_matrix
from .skeleton import CANONICAL_PARENTS, PART_INDEX

EVAL_FPS = 30.0

#: (key, label, unit) of every column, in table order.
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("mse", "MSE", "cm (squared joint error over height)"),
    ("mse_lc", "MSE^lc", "cm (root-relative)"),
    ("contact_error", "Contact Error", "arm radii squared"),
    ("penetration", "Penetration (%)", "% of arm vertices inside the body, mean over frames"),
    ("jitter", "Jitter", "1/s^2 (joint acceleration over height)"),
    ("hand_cosine", "Hand cos", "hand->head / hand->hand direction cosine with the source, mean over frames"),
    ("torso_dev", "Torso dev", "deg, hips/spine global rotation from the source's (= Copy's), per-frame max, mean"),
)
METRICS = tuple(k for k, _, _ in COLUMNS)
RESERVED_ROWS = ("Source", "Copy")


# -- geometry for the metrics ---------------------------------------------------------------------------
@dataclass
class _CharacterGeometry:
    sensors: torch.Tensor  # (S, 4, 3) rest sensors of the metrics layout
    sensor_weights: torch.Tensor  # (S, 22)
    sensor_valid: torch.Tensor  # (S,)
    body_split: object  # meshret.metrics.penetration.BodySplit


class MetricGeometry:
    """Per-character data the metrics need (metric-layout sensors, the arm/body split), built once."""

    def __init__(self, layout="paper"):
        from .sensors import as_layout

        self.layout = as_layout(layout)
        coords, parts = self.layout.coords(), self.layout.parts()
        hand_bones = [i for i, b in enumerate(self.layout.bones) if b.name in ("LeftHand", "RightHand")]
        hand = torch.isin(coords[:, 0].long(), torch.tensor(hand_bones, dtype=torch.long))
        arms = (parts == PART_INDEX["left_arm"]) | (parts == PART_INDEX["right_arm"])
        self.hand_sensors = hand.nonzero()[:, 0]
        self.body_sensors = (~arms).nonzero()[:, 0]
        if not len(self.hand_sensors) or not len(self.body_sensors):
            raise ConfigError(f"metrics layout {self.layout!r}: contact error needs sensors on the hands "
                              "(bones LeftHand/RightHand) and on non-arm parts")
        self._cache: dict[str, _CharacterGeometry] = {}

    def __call__(self, character) -> _CharacterGeometry:
        key = character.digest()
        if key not in self._cache:
            from .metrics.penetration import split_body
            from .sensors import extract_sensors

            s = extract_sensors(character, self.layout)
            self._cache[key] = _CharacterGeometry(s.as_tensor(), s.weights, s.valid,
                                                  split_body(character.faces, character.parts, character.vertices))
        return self._cache[key]


@dataclass
class _Posed:
    """A clip on a character, with what every metric needs."""

    joints: torch.Tensor  # (T, 22, 3)
    sensors: torch.Tensor  # (T, S, 3) sensor points
    valid: torch.Tensor  # (S,)
    penetration: torch.Tensor  # (T',) per-frame ratios on the sampled frames
    jitter_sum: float
    jitter_n: int
    glob: torch.Tensor | None = None  # (T, 22, 3, 3) global rotations (posture metrics)


def _pose(character, motion: Motion, geometry: MetricGeometry, penetration_stride: int) -> _Posed:
    from .metrics import joint_positions, penetration, pose_vertices
    from .metrics.jitter import jitter_values
    from .sensors import pose_sensors

    g = geometry(character)
    R = rotation_6d_to_matrix(motion.rotations)
    root = motion.root
    with torch.no_grad():
        joints = joint_positions(character, R, root)
        sensors = pose_sensors(g.sensors, g.sensor_weights, R[None], root[None], character.skeleton.offsets,
                               CANONICAL_PARENTS)[0, :, :, 0]
        sub = slice(None, None, max(1, int(penetration_stride)))
        verts = pose_vertices(character, R[sub], root[sub])
        ratio = penetration(verts, character.faces, character.parts, split=g.body_split).ratio
        jit = jitter_values(joints, float(character.height), motion.fps)
        from .kinematics import forward_kinematics

        glob = forward_kinematics(R, root, character.skeleton.offsets, CANONICAL_PARENTS)[0]
    return _Posed(joints, sensors, g.sensor_valid, ratio, float(jit.double().sum()), int(jit.numel()), glob)


def _posture(src: _Posed, posed: _Posed) -> dict:
    """Hand-direction cosine and torso deviation (:mod:`meshret.metrics.posture`) of a posed clip against the source."""
    from .metrics.posture import hand_direction_cosine_per_frame, torso_deviation

    T = posed.joints.shape[0]
    return {"hand_cosine": _stat(hand_direction_cosine_per_frame(src.joints, posed.joints).mean(), T),
            "torso_dev": _stat(torso_deviation(posed.glob, src.glob).mean(), T)}


def _stat(value, n) -> dict:
    return {"value": None if value is None else float(value), "n": int(n)}


def pair_rows(source_motion: Motion, source, target, outputs: dict[str, Motion], gt: Motion | None = None, *,
              geometry: MetricGeometry | None = None, penetration_stride: int = 2,
              source_posed: _Posed | None = None) -> dict[str, dict[str, dict]]:
    """Metrics of one (source clip, target) pair for the Source row and every output row.

    Args:
        source_motion: the source clip at 30 fps, on ``source``.
        source, target: :class:`~meshret.Character`.
        outputs: row name -> the retargeted clip on ``target`` (same frames as ``source_motion``).
        gt: the ground-truth clip on ``target`` (same frames), or None.
        geometry: the per-character metric data (a fresh ``paper`` one when omitted).
        penetration_stride: evaluate penetration on every n-th frame.
        source_posed: a precomputed ``_pose`` of the source (shared between targets).

    Returns:
        ``{row: {metric: {"value": float | None, "n": int}}}`` with ``n`` what the value averages
        over (joint-frames, contact pairs, frames); rows ``Source`` then ``outputs`` in order.
    """
    from .metrics import contact_error, joint_mse, joint_positions

    geometry = geometry or MetricGeometry("paper")
    src = source_posed or _pose(source, source_motion, geometry, penetration_stride)
    gt_joints = None
    if gt is not None:
        if gt.num_frames != source_motion.num_frames:
            raise ValueError(f"ground truth has {gt.num_frames} frames, the source clip {source_motion.num_frames}")
        gt_joints = joint_positions(target, rotation_6d_to_matrix(gt.rotations), gt.root)
    r_src, r_tgt = float(source.arm_radius), float(target.arm_radius)

    def row(posed: _Posed, radius: float, with_mse: bool) -> dict:
        out = {}
        T, J = posed.joints.shape[:2]
        if with_mse and gt_joints is not None:
            out["mse"] = _stat(joint_mse(posed.joints, gt_joints, float(target.height)), T * J)
            out["mse_lc"] = _stat(joint_mse(posed.joints, gt_joints, float(target.height), local=True), T * J)
        else:
            out["mse"], out["mse_lc"] = _stat(None, 0), _stat(None, 0)
        err, n = contact_error(src.sensors, posed.sensors, geometry.hand_sensors, geometry.body_sensors,
                               src.valid, posed.valid, r_src, radius)
        out["contact_error"] = _stat(err, n)
        out["penetration"] = _stat(100.0 * float(posed.penetration.double().mean()) if len(posed.penetration) else 0.0,
                                   len(posed.penetration))
        out["jitter"] = _stat(posed.jitter_sum / posed.jitter_n if posed.jitter_n else 0.0, posed.jitter_n)
        out.update(_posture(src, posed))  # issue 15: meshret.metrics.posture
        return out

    rows = {"Source": row(src, r_src, with_mse=False)}
    for name, motion in outputs.items():
        if motion.num_frames != source_motion.num_frames:
            raise ValueError(f"{name}: {motion.num_frames} frames retargeted from a {source_motion.num_frames}-frame clip")
        rows[name] = row(_pose(target, motion, geometry, penetration_stride), r_tgt, with_mse=True)
    return rows


# -- aggregation --------------------------------------------------------------------------------------
def _pool(stats: list[dict]):
    """Pooled mean of ``{"value", "n"}`` statistics: Σ v·n / Σ n; unweighted mean if every n is 0; None if none."""
    have = [s for s in stats if s is not None and s.get("value") is not None]
    if not have:
        return None
    n = sum(int(s["n"]) for s in have)
    if n > 0:
        return sum(float(s["value"]) * int(s["n"]) for s in have if int(s["n"]) > 0) / n
    return sum(float(s["value"]) for s in have) / len(have)


def aggregate(pairs: list[dict], rows: list[str] | None = None, splits=SPLITS) -> dict:
    """Per-split and average tables from per-pair records.

    Args:
        pairs: records ``{"split": NAME, "rows": {row: {metric: {"value", "n"}}}}`` (as in
            ``evaluate(...)["pairs"]``).
        rows: the row order (default: first appearance).
        splits: the split names (every one gets a table, with None values when it has no pair).

    Returns:
        ``{"splits": {split: {row: {metric: value}}}, "average": {row: {metric: value}}}``: pooled
        within a split, the unweighted mean of the split values for the average.
    """
    if rows is None:
        rows = []
        for p in pairs:
            rows += [r for r in p["rows"] if r not in rows]
    out_splits = {}
    for s in splits:
        mine = [p for p in pairs if p["split"] == s]
        out_splits[s] = {r: {m: _pool([p["rows"].get(r, {}).get(m) for p in mine]) for m in METRICS} for r in rows}
    average = {}
    for r in rows:
        average[r] = {}
        for m in METRICS:
            vals = [out_splits[s][r][m] for s in splits if out_splits[s][r][m] is not None]
            average[r][m] = sum(vals) / len(vals) if vals else None
    return {"splits": out_splits, "average": average}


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
    from tqdm.auto import tqdm

    from .training import make_datamodule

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
    pairs, source_cache = [], {}
    for s, ci, t in tqdm(todo, desc="meshret evaluate", disable=not progress):
        clip = lib.clips[ci]
        source, target = lib.characters[clip.character], lib.characters[names[t]]
        motion = _motion(clip)
        gt_clip = clip if names[t] == clip.character else lib.find(names[t], clip.motion)
        gt = _motion(gt_clip) if gt_clip is not None and gt_clip.num_frames == clip.num_frames else None
        if gt is not None and gt.num_frames != motion.num_frames:
            gt = None
        t0 = time.time()
        if ci not in source_cache:
            source_cache[ci] = _pose(source, motion, geometry, penetration_stride)
        timing["Source"] += time.time() - t0
        outputs = {}
        for name, retargeter, steps in plan:
            t0 = time.time()
            r = retargeter if retargeter is not None else _copy_retargeter()
            outputs[name] = r.retarget(motion, source, target, refine=steps)
            timing[name] += time.time() - t0
        t0 = time.time()
        pair = pair_rows(motion, source, target, outputs, gt, geometry=geometry, penetration_stride=penetration_stride,
                         source_posed=source_cache[ci])
        metrics_time = time.time() - t0
        for name in outputs:
            timing[name] += metrics_time / max(1, len(outputs))
        pairs.append({"split": s, "source": clip.character, "motion": clip.motion, "target": names[t],
                      "frames": motion.num_frames, "has_gt": gt is not None, "rows": pair})
    tables = aggregate(pairs, rows)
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
        "columns": [{"key": k, "label": lab, "unit": u} for k, lab, u in COLUMNS],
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
    from .diagnosis import FLAG_RATIO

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
        from .retarget import Retargeter

        _COPY = Retargeter.copy()
    return _COPY


def _ordinal(n: int) -> str:
    return f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"


# -- output -------------------------------------------------------------------------------------------
def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return f"{v:.{digits}f}"


def _n(k: int, word: str) -> str:
    return f"{k} {word}{'' if k == 1 else 's'}"


def _rows_of(result: dict) -> list[str]:
    rows = result.get("meta", {}).get("rows")
    return list(rows) if rows else list(result.get("average", {}))


def _blocks(result: dict) -> list[tuple[str, str, dict]]:
    counts = result.get("meta", {}).get("counts", {})
    out = []
    for s, table in result["splits"].items():
        c = counts.get(s)
        info = (f"{_n(c['pairs'], 'pair')}, {c['with_ground_truth']} with ground truth, {c['frames']} frames, "
                f"{_n(c['contact_pairs'], 'source contact pair')}") if c else ""
        out.append((s, info, table))
    out.append(("Average", "mean over the splits", result["average"]))
    return out


def _flag_ratio() -> float:
    from .diagnosis import FLAG_RATIO

    return FLAG_RATIO


def format_table(result: dict, digits: int = 4) -> str:
    """The result as text: one rows x columns table per split, then the average over splits."""
    rows = _rows_of(result)
    labels = [lab for _, lab, _ in COLUMNS]
    width0 = max([len("Method")] + [len(r) for r in rows])
    widths = [max(len(lab), digits + 6) for lab in labels]
    meta = result.get("meta", {})
    lines = []
    head = "meshret evaluation"
    if meta.get("recipe"):
        head += f": recipe {meta['recipe']}"
    if meta.get("dataset"):
        head += f" on {meta['dataset']}"
    lines.append(head)
    if meta.get("notes"):
        lines.append(f"({meta['notes']})")
    sources = result.get("sources")
    if sources:
        bad = [d for d in sources if d["penetrating"]]
        lines.append(f"source diagnosis: {len(bad)} of {len(sources)} source clips are PENETRATING (mean share of "
                     f"arm vertices inside the performer's body above {100 * _flag_ratio():g} %)"
                     + (": " + ", ".join(f"{d['character']}/{d['motion']} {100 * d['mean_ratio']:.1f} %"
                                         for d in bad[:5]) + (" ..." if len(bad) > 5 else "") if bad else ""))
    for name, info, table in _blocks(result):
        lines.append("")
        lines.append(f"== {name}" + (f" ({info})" if info else "") + " ==")
        lines.append("  ".join(["Method".ljust(width0)] + [lab.rjust(w) for lab, w in zip(labels, widths)]))
        for r in rows:
            vals = table.get(r, {})
            lines.append("  ".join([r.ljust(width0)] + [_fmt(vals.get(k), digits).rjust(w)
                                                         for (k, _, _), w in zip(COLUMNS, widths)]))
    return "\n".join(lines) + "\n"


def to_markdown(result: dict, digits: int = 4) -> str:
    """The result as Markdown: the average table, one table per split, and per-metric split tables."""
    rows = _rows_of(result)
    meta = result.get("meta", {})
    labels = [lab.replace("^lc", "<sup>lc</sup>") for _, lab, _ in COLUMNS]
    out = ["# meshret evaluation" + (f": `{meta['recipe']}`" if meta.get("recipe") else ""), ""]
    if meta:
        if meta.get("dataset"):
            out.append(f"- dataset: `{meta['dataset']}`")
        for name, path in (meta.get("checkpoints") or {}).items():
            out.append(f"- {name}: `{path}`")
        if meta.get("metrics_layout"):
            out.append(f"- contact sensors: `{meta['metrics_layout']}` layout for every row")
        if meta.get("notes"):
            out.append(f"- {meta['notes']}")
        out.append("")
    blocks = _blocks(result)
    for name, info, table in [blocks[-1]] + blocks[:-1]:
        out.append(f"## {name}" + (f" ({info})" if info else ""))
        out.append("")
        out.append("| Method | " + " | ".join(labels) + " |")
        out.append("|---|" + "---:|" * len(labels))
        for r in rows:
            vals = table.get(r, {})
            out.append(f"| {r} | " + " | ".join(_fmt(vals.get(k), digits) for k, _, _ in COLUMNS) + " |")
        out.append("")
    splits = list(result["splits"])
    out.append("## By split")
    out.append("")
    for (k, _, _), lab in zip(COLUMNS, labels):
        out.append(f"**{lab}**")
        out.append("")
        out.append("| Method | " + " | ".join(splits) + " | Average |")
        out.append("|---|" + "---:|" * (len(splits) + 1))
        for r in rows:
            cells = [_fmt(result["splits"][s].get(r, {}).get(k), digits) for s in splits]
            cells.append(_fmt(result["average"].get(r, {}).get(k), digits))
            out.append(f"| {r} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def _atomic_write(path: Path, text: str) -> None:
    from .atomic import atomic_write_text

    atomic_write_text(path, text)


def write_outputs(result: dict, out_dir) -> dict[str, Path]:
    """Write ``evaluation.json`` and ``evaluation.md`` into ``out_dir`` (created), each atomically."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "evaluation.json", "markdown": out / "evaluation.md"}
    _atomic_write(paths["json"], json.dumps(result, indent=1) + "\n")
    _atomic_write(paths["markdown"], to_markdown(result))
    return paths
