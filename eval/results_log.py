"""The JSON-lines results log of the benchmark grids (one evaluated cell per line, written by
eval.sweep.run): reading it back, and the number format of the reports built on it."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any


def load_results(path: Path) -> list[dict[str, Any]]:
    """Every record of a results log, in file order."""
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def fmt(x: float | None, digits: int = 3) -> str:
    """A number for a report table; missing or NaN values as a dash."""
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"
