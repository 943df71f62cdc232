"""The sweep's table and plots, from the cells' records.

``table.json`` / ``table.md`` hold one row per finished cell (its axes and metrics, in grid order)
and the comparison over seeds of ``eval.compare`` (the ``reward-eval compare`` report: mean, std,
IQM and bootstrap intervals per dataset and method, paired differences against ``mixup = "none"``),
and nothing that depends on where or how fast a cell ran, so two engines give identical files. The
plots are that report's grouped bars (``compare_METRIC.png``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from bench.grid import DATA_AXES, Grid
from eval.registry import HEADLINE
from prefdata.common.atomic import atomic_path

REPLICATE_AXES = ("seed",) + DATA_AXES[1:]
"""Axes aggregated over (replicates): a group is one dataset, teacher and method."""
PLOT_METRICS = HEADLINE


def _metric_names(rows: list[dict]) -> list[str]:
    names: dict[str, None] = {}
    for r in rows:
        names.update(dict.fromkeys(r["metrics"]))
    return list(names)


def method_label(grid: Grid, axes: dict) -> str:
    """The method of a cell: its mixup value and every other non-replicate training axis."""
    parts = [str(v) if k == "mixup" else f"{k}={v}" for k, v in axes.items()
             if k not in ("dataset",) + DATA_AXES + REPLICATE_AXES]
    return ",".join(parts) or str(grid.fixed.get("mixup", "all"))


def _teacher(record: dict) -> str:
    return record["axes"].get("teacher") or record["dataset"]["teacher"] or "file labels"


def comparison(grid: Grid, done: list[dict]) -> dict | None:
    """``eval.compare_results`` over the done cells, grouped by dataset/teacher and method."""
    from eval.compare import compare_results
    from eval.config import METRICS, CompareConfig

    if not done:
        return None
    names = _metric_names(done)
    metrics = tuple(m for m in METRICS if m in names) or tuple(names)
    results = [{"run": r["label"], "method": method_label(grid, r["axes"]), "env": r["axes"]["dataset"],
                "teacher": _teacher(r), "seed": r["axes"].get("seed"), "dataset_sha256": r["dataset"]["key"],
                **r["metrics"]} for r in done]
    return compare_results(results, CompareConfig(metrics=metrics))


def table(grid: Grid, records: dict[str, dict]) -> dict:
    """Axes, metric names, one row per done cell, the counts of each status, and the comparison."""
    done = [records[c.key] for c in grid.cells if records[c.key]["status"] == "done"]
    axes = list(grid.cells[0].axes) if grid.cells else []
    status = {s: sum(r["status"] == s for r in records.values()) for s in ("done", "failed", "pending")}
    rows = [{"cell": r["label"], "key": r["key"], "axes": r["axes"], "metrics": r["metrics"]} for r in done]
    return {"name": grid.name, "axes": axes, "metrics": _metric_names(rows), "status": status, "rows": rows,
            "compare": comparison(grid, done)}


def _fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def markdown(t: dict, records: dict[str, dict]) -> str:
    from eval.compare import format_table

    s = t["status"]
    lines = [f"# Sweep {t['name']}", "", f"{s['done']} done, {s['failed']} failed, {s['pending']} pending.", ""]
    if t["compare"]:
        shown = [m for m in PLOT_METRICS if m in t["compare"]["metrics"]] or t["compare"]["metrics"][:3]
        lines += ["## Over seeds (mean ± std [95% bootstrap CI of the mean])", "", "```",
                  format_table(t["compare"], shown), "```", ""]
    shown = [m for m in t["metrics"] if m in (t["compare"] or {}).get("metrics", ())] or t["metrics"]
    head = t["axes"] + shown
    lines += ["## Cells (every metric: table.json)", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in t["rows"]:
        cells = [_fmt(r["axes"][a]) for a in t["axes"]] + [_fmt(r["metrics"].get(m, "")) for m in shown]
        lines.append("| " + " | ".join(cells) + " |")
    failed = [r for r in records.values() if r["status"] == "failed"]
    if failed:
        lines += ["", "## Failed cells", ""]
        lines += [f"- `{r['label']}` ({r.get('stage', 'cell')}): {r['error']}" for r in failed]
    return "\n".join(lines) + "\n"


def _write_text(path: Path, text: str) -> None:
    with atomic_path(path, force=True) as tmp:
        tmp.write_text(text)


def write_tables(grid: Grid, records: dict[str, dict]) -> dict:
    t = table(grid, records)
    _write_text(grid.out / "table.json", json.dumps(t, indent=1, allow_nan=True) + "\n")
    _write_text(grid.out / "table.md", markdown(t, records))
    return t


def write_plots(grid: Grid, t: dict) -> list[Path]:
    """The comparison's grouped bar plots (one per metric), as ``reward-eval compare --plots``."""
    from eval.cli import write_compare_plots

    if not t["compare"]:
        return []
    metrics = [m for m in PLOT_METRICS if m in t["compare"]["metrics"]] or t["compare"]["metrics"][:3]
    return write_compare_plots(t["compare"], grid.out, force=True, metrics=metrics)
