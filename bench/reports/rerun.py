"""Cells trained again against their logged results: does a grid's result reproduce?

    python -m bench.reports.rerun LOGGED.jsonl RERUN.jsonl [--metric NAME ...] [--out FILE.md [--force]]

``RERUN.jsonl`` is the results log of a sweep folder that adopted ``LOGGED.jsonl`` with
``reward-sweep adopt GRID LOGGED.jsonl --rerun AXIS=VALUE --out DIR`` and then ran: its cells that
were trained there (no ``adopted_from``) are matched to ``LOGGED``'s records by key, and each
``--metric`` (default: every metric both records have) is compared value by value. A value is
"identical" when its float is the same bit for bit; otherwise the difference is printed as it is.
Each row names the CPU each record ran on (``cpu``), since a different CPU (AVX2 against AVX-512,
say) may change floating-point results while the same CPU gives the same bytes.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from eval.results_log import done_records, fmt
from prefdata.common.atomic import atomic_path, check_writable
from prefdata.common.errors import PrefDataError


def pairs(logged: Path, rerun: Path) -> list[tuple[dict, dict]]:
    """(logged record, rerun record) for every cell the rerun log trained itself, in its order."""
    before = {r["key"]: r for _, r in done_records([logged], {"key": str, "metrics": dict})}
    trained = [r for _, r in done_records([rerun], {"key": str, "metrics": dict}) if "adopted_from" not in r]
    if not trained:
        raise PrefDataError(f"{rerun}: no cell trained there (every finished cell was adopted, or none is finished)")
    unmatched = [r.get("label", r["key"][:12]) for r in trained if r["key"] not in before]
    if unmatched:
        raise PrefDataError(f"{rerun}: {len(unmatched)} trained cells have no finished record in {logged} "
                            f"(first: {unmatched[0]})")
    return [(before[r["key"]], r) for r in trained]


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def compare(matched: list[tuple[dict, dict]], metrics: list[str] | None = None) -> dict:
    """Per metric, per cell: the two values, their difference and whether they are identical."""
    if metrics is None:
        metrics = sorted(set.intersection(*(set(a["metrics"]) & set(b["metrics"]) for a, b in matched)))
        metrics = [m for m in metrics if all(isinstance(a["metrics"][m], (int, float)) for a, _ in matched)]
    rows = []
    for a, b in matched:
        for m in metrics:
            if m not in a["metrics"] or m not in b["metrics"]:
                raise PrefDataError(f"cell {a.get('label', a['key'][:12])}: metric {m!r} is not in both records")
            x, y = a["metrics"][m], b["metrics"][m]
            rows.append({"label": a.get("label", a["key"][:12]), "metric": m, "logged": x, "rerun": y,
                         "difference": None if x is None or y is None else y - x, "identical": _same(x, y),
                         "cpu_logged": a.get("cpu"), "cpu_rerun": b.get("cpu")})
    summary = {}
    for m in metrics:
        mine = [r for r in rows if r["metric"] == m]
        diffs = [abs(r["difference"]) for r in mine if r["difference"] is not None and not math.isnan(r["difference"])]
        summary[m] = {"cells": len(mine), "identical": sum(r["identical"] for r in mine),
                      "max_abs_difference": max(diffs) if diffs else None}
    return {"metrics": metrics, "rows": rows, "summary": summary}


def markdown(result: dict, logged: Path, rerun: Path) -> str:
    lines = [f"# Rerun of {len({r['label'] for r in result['rows']})} cells: {rerun} against {logged}", ""]
    for m in result["metrics"]:
        s = result["summary"][m]
        lines += [f"## {m}: {s['identical']} of {s['cells']} identical"
                  + ("" if s["max_abs_difference"] in (None, 0) else f", largest difference {s['max_abs_difference']:.4g}"),
                  "", "| cell | logged | rerun | rerun - logged | CPU logged | CPU rerun |", "|---|---:|---:|---:|---|---|"]
        for r in (r for r in result["rows"] if r["metric"] == m):
            diff = "identical" if r["identical"] else fmt(r["difference"], 4)
            lines.append(f"| {r['label']} | {fmt(r['logged'], 4)} | {fmt(r['rerun'], 4)} | {diff} | "
                         f"{r['cpu_logged'] or '?'} | {r['cpu_rerun'] or '?'} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("logged", type=Path, metavar="LOGGED.jsonl", help="the results log the rerun adopted")
    p.add_argument("rerun", type=Path, metavar="RERUN.jsonl", help="the rerun sweep folder's results.jsonl")
    p.add_argument("--metric", action="append", default=None, help="a metric to compare (repeatable; default all)")
    p.add_argument("--out", type=Path, default=None, help="also write the report to this markdown file")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    args = p.parse_args(argv)
    try:
        if args.out is not None:
            check_writable(args.out, args.force)
        text = markdown(compare(pairs(args.logged, args.rerun), args.metric), args.logged, args.rerun)
    except PrefDataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(text, end="")
    if args.out is not None:
        with atomic_path(args.out, args.force) as tmp:
            tmp.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
