"""The evaluation result as text: the terminal table, Markdown, and the JSON + Markdown files."""

from __future__ import annotations

import json
import math
from pathlib import Path


def _columns(result: dict) -> list[tuple[str, str, str]]:
    """(key, label, unit) of the result's columns (its ``meta.columns``; the default metrics otherwise)."""
    cols = result.get("meta", {}).get("columns")
    if cols:
        return [(c["key"], c["label"], c["unit"]) for c in cols]
    from .pairs import columns

    return columns()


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
    from ..diagnosis import FLAG_RATIO

    return FLAG_RATIO


def format_table(result: dict, digits: int = 4) -> str:
    """The result as text: one rows x columns table per split, then the average over splits."""
    rows = _rows_of(result)
    COLUMNS = _columns(result)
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
    COLUMNS = _columns(result)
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
    from ..atomic import atomic_write_text

    atomic_write_text(path, text)


def write_outputs(result: dict, out_dir) -> dict[str, Path]:
    """Write ``evaluation.json`` and ``evaluation.md`` into ``out_dir`` (created), each atomically."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "evaluation.json", "markdown": out / "evaluation.md"}
    _atomic_write(paths["json"], json.dumps(result, indent=1) + "\n")
    _atomic_write(paths["markdown"], to_markdown(result))
    return paths
