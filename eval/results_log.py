"""The JSON-lines results log of the benchmark grids: one evaluated cell per line, appended as it
finishes, so an interrupted grid keeps everything done so far and resumes by skipping logged cells."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any


def finished_cells(path: Path) -> set[str]:
    """The ``cell`` keys already logged in ``path`` (empty when it does not exist yet)."""
    if not path.exists():
        return set()
    return {json.loads(line)["cell"] for line in path.read_text().splitlines() if line.strip()}


def append_line(path: Path, record: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        f.write(json.dumps(record, default=float) + "\n")


def load_results(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def fmt(x: float | None, digits: int = 3) -> str:
    """A number for a report table; missing or NaN values as a dash."""
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"
