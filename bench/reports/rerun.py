"""Cells trained again against their logged results: does a grid's result reproduce?

    python -m bench.reports.rerun LOGGED.jsonl RERUN.jsonl [--metric NAME ...] [--out FILE.md [--force]]

``RERUN.jsonl`` is the results log of a sweep folder that adopted ``LOGGED.jsonl`` with
``reward-sweep adopt GRID LOGGED.jsonl --rerun AXIS=VALUE --out DIR`` and then ran: its cells that
were trained there (no ``adopted_from``) and that ``LOGGED`` records as done are matched to those
records by key, and each ``--metric`` (default: every numeric metric both records have) is compared
value by value. A value is "identical" when it has the same type and, for a float, the same eight
bytes; otherwise the difference is printed as it is. Cells trained there that ``LOGGED`` does not
record as done (pending there) are listed, not compared. A rerun record that is the logged run
itself (the same host, process and wall time) is refused. Each row names the CPU each record ran on
(``cpu``), since a different CPU (AVX2 against AVX-512, say) may change floating-point results while
the same CPU gives the same bytes.
"""

from __future__ import annotations

import argparse
import math
import struct
import sys
from collections.abc import Sequence
from pathlib import Path

from eval.results_log import done_records, fmt
from prefdata.common.atomic import atomic_path, check_writable
from prefdata.common.errors import PrefDataError


def pairs(logged: Path, rerun: Path) -> tuple[list[tuple[dict, dict]], list[str]]:
    """(logged record, rerun record) for every cell the rerun log trained itself that the logged log
    records as done, in the rerun's order; and the labels of the cells trained there that it does
    not record as done (pending in the logged log: trained for the first time)."""
    from bench.run import same_run

    before = {r["key"]: r for _, r in done_records([logged], {"key": str, "metrics": dict})}
    trained = [r for _, r in done_records([rerun], {"key": str, "metrics": dict}) if "adopted_from" not in r]
    matched = [(before[r["key"]], r) for r in trained if r["key"] in before]
    if not matched:
        raise PrefDataError(f"{rerun}: no cell trained there that {logged} records as done "
                            f"({len(trained)} cells trained there)")
    same = [_label(b) for a, b in matched if same_run(a, b)]
    if same:
        raise PrefDataError(f"{rerun}: {len(same)} of its cells are the logged runs themselves, not reruns "
                            f"(first: {same[0]}: same host, process and wall time)")
    return matched, [_label(r) for r in trained if r["key"] not in before]


def _label(record: dict) -> str:
    return str(record.get("label", record["key"][:12]))


def _number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def same_value(a: object, b: object) -> bool:
    """Identical bit for bit: the same type and, for floats, the same eight bytes (so -0.0 is not
    0.0); any NaN is taken as the same as any NaN."""
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or struct.pack("<d", a) == struct.pack("<d", b)
    return type(a) is type(b) and a == b


def compare(matched: list[tuple[dict, dict]], metrics: Sequence[str] | None = None) -> dict:
    """Per metric, per cell: the two values, their difference and whether they are identical."""
    if metrics is None:
        common = sorted(set.intersection(*(set(a["metrics"]) & set(b["metrics"]) for a, b in matched)))
        metrics = [m for m in common
                   if all(_number(a["metrics"][m]) and _number(b["metrics"][m]) for a, b in matched)]
        if not metrics:
            raise PrefDataError("the logged and rerun records share no numeric metric")
    rows = []
    for a, b in matched:
        for m in metrics:
            if m not in a["metrics"] or m not in b["metrics"]:
                raise PrefDataError(f"cell {_label(a)}: metric {m!r} is not in both records")
            x, y = a["metrics"][m], b["metrics"][m]
            if not (_number(x) and _number(y)):
                raise PrefDataError(f"cell {_label(a)}: metric {m!r} is not a number in both records ({x!r}, {y!r})")
            rows.append({"label": _label(a), "metric": m, "logged": x, "rerun": y, "difference": y - x,
                         "identical": same_value(x, y), "type_differs": type(x) is not type(y),
                         "cpu_logged": a.get("cpu"), "cpu_rerun": b.get("cpu")})
    summary = {}
    for m in metrics:
        mine = [r for r in rows if r["metric"] == m]
        diffs = [abs(r["difference"]) for r in mine if not math.isnan(r["difference"])]
        summary[m] = {"cells": len(mine), "identical": sum(r["identical"] for r in mine),
                      "max_abs_difference": max(diffs) if diffs else None}
    return {"metrics": list(metrics), "rows": rows, "summary": summary}


def _difference(row: dict) -> str:
    if row["identical"]:
        return "identical"
    text = f"{row['difference']:.4g}"
    if row["type_differs"]:
        text += f" ({type(row['logged']).__name__} logged, {type(row['rerun']).__name__} rerun)"
    return text


def markdown(result: dict, logged: Path, rerun: Path, new: Sequence[str] = ()) -> str:
    lines = [f"# Rerun of {len({r['label'] for r in result['rows']})} cells: {rerun} against {logged}", ""]
    if new:
        lines += [f"Also trained there, not recorded as done in {logged} (not compared): {len(new)} cells, "
                  + ", ".join(new[:5]) + (", ..." if len(new) > 5 else "") + ".", ""]
    for m in result["metrics"]:
        s = result["summary"][m]
        largest = s["max_abs_difference"]
        lines += [f"## {m}: {s['identical']} of {s['cells']} identical"
                  + (f", largest difference {largest:.4g}" if largest else ""),
                  "", "| cell | logged | rerun | rerun - logged | CPU logged | CPU rerun |", "|---|---:|---:|---:|---|---|"]
        for r in (r for r in result["rows"] if r["metric"] == m):
            lines.append(f"| {r['label']} | {fmt(r['logged'], 4)} | {fmt(r['rerun'], 4)} | {_difference(r)} | "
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
        matched, new = pairs(args.logged, args.rerun)
        text = markdown(compare(matched, args.metric), args.logged, args.rerun, new)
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
