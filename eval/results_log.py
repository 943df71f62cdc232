"""The JSON-lines results log of the benchmark grids (one evaluated cell per line, written by
bench.run): reading it back, and the number format of the reports built on it."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from prefdata.common.errors import PrefDataError
from prefdata.common.readers import Each, Num, Opt, check, read_json_lines

METRICS = Each(Opt(Num(float, finite=False)), values=True)
"""A cell's metrics: an object of numbers (NaN where a metric could not be computed) or nulls."""
DONE_RECORD = {"axes": {"seed": Num(int, 0)}, "dataset": dict, "metrics": METRICS, "wall_s": Opt(Num(float, 0))}
"""What a finished cell's line must hold for the reports that read it back."""


def load_results(path: Path) -> list[dict[str, Any]]:
    """Every line of a results log, each a JSON object (checked: a line that is no JSON, or a list,
    is one error naming the file and line); a finished cell's line (``"status": "done"``) must hold
    ``DONE_RECORD``'s fields: integer seeds, numeric metrics."""
    records = read_json_lines(path, dict)
    for n, r in enumerate(records, 1):
        if r.get("status") == "done":
            check(r, DONE_RECORD, f"{path} (record {n})")
    return records


def done_records(paths: Sequence[Path], schema: dict | None = None) -> list[tuple[Path, dict[str, Any]]]:
    """The finished cells (``"status": "done"``) of every log, in file order, each with the log it
    came from; ``schema``: the further fields a report reads, checked on each (``readers.check``)."""
    out = []
    for path in paths:
        if not path.exists():
            raise PrefDataError(f"{path}: no such results log")
        for n, r in enumerate(load_results(path), 1):
            if r.get("status") != "done":
                continue
            if schema is not None:
                check(r, schema, f"{path} (record {n})")
            out.append((path, r))
    return out


def read_results_file(path: str | Path) -> list[dict[str, Any]]:
    """Evaluation results stored one JSON object a line (``reward-eval compare --results``): a
    regular file, each line an object; ``eval.compare.compare_results`` checks the fields."""
    return read_json_lines(path, dict, what="results file")


def fmt(x: float | None, digits: int = 3) -> str:
    """A number for a report table; missing or NaN values as a dash."""
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def machines_text(cpus: list[str | None]) -> str:
    """Which CPUs the cells ran on, with counts (the record's ``cpu``; older logs have none): results
    from two CPUs differ in their last bits and their wall times do not compare."""
    counts = Counter(cpu or "not recorded (logged before a cell's record named its CPU)" for cpu in cpus)
    return "Cells by CPU: " + "; ".join(f"{name}: {n}" for name, n in counts.items()) + "."
