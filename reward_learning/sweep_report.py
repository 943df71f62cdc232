"""The sweep's table and plots, from the cells' records.

``table.json`` / ``table.md`` hold one row per finished cell (its axes and metrics, in grid order) and
nothing that depends on where or how fast a cell ran, so two engines give identical files.
"""

from __future__ import annotations

import math
from pathlib import Path

from prefdata.atomic import atomic_path
from reward_learning.sweep_grid import Grid


def _metric_names(rows: list[dict]) -> list[str]:
    names: dict[str, None] = {}
    for r in rows:
        names.update(dict.fromkeys(r["metrics"]))
    return list(names)


def table(grid: Grid, records: dict[str, dict]) -> dict:
    """The results table: axes, metric names, one row per done cell, and the counts of each status."""
    done = [records[c.key] for c in grid.cells if records[c.key]["status"] == "done"]
    axes = list(grid.cells[0].axes) if grid.cells else []
    status = {s: sum(r["status"] == s for r in records.values()) for s in ("done", "failed", "pending")}
    rows = [{"cell": r["label"], "key": r["key"], "axes": r["axes"], "metrics": r["metrics"]} for r in done]
    return {"name": grid.name, "axes": axes, "metrics": _metric_names(rows), "status": status, "rows": rows}


def _fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def markdown(t: dict, records: dict[str, dict]) -> str:
    s = t["status"]
    lines = [f"# Sweep {t['name']}", "",
             f"{s['done']} done, {s['failed']} failed, {s['pending']} pending.", ""]
    head = t["axes"] + t["metrics"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in t["rows"]:
        cells = [_fmt(r["axes"][a]) for a in t["axes"]] + [_fmt(r["metrics"].get(m, "")) for m in t["metrics"]]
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
    import json

    t = table(grid, records)
    _write_text(grid.out / "table.json", json.dumps(t, indent=1, allow_nan=True) + "\n")
    _write_text(grid.out / "table.md", markdown(t, records))
    return t


def write_plots(grid: Grid, records: dict[str, dict]) -> list[Path]:
    return []
