"""Every committed results log still pairs with its grid: expanding the grid file on the current
code gives every key the log holds, so a moved module or a renamed option reruns no finished cell
(``reward-sweep adopt`` finds them all)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench.grid import MOVED_CELLS, cell_key_name, read_grid

ROOT = Path(__file__).resolve().parents[1]
LOGS = sorted(p for p in (ROOT / "docs" / "results").rglob("results.jsonl")
              if (ROOT / "datasets" / "grids" / f"{p.parent.name}.toml").is_file())


def test_the_committed_logs_are_found():
    assert len(LOGS) >= 9


@pytest.mark.parametrize("log", LOGS, ids=[p.parent.name for p in LOGS])
def test_a_committed_log_keeps_its_keys(log: Path, monkeypatch):
    monkeypatch.chdir(ROOT)  # the grids name their folders relative to the repository root
    grid = read_grid(Path("datasets") / "grids" / f"{log.parent.name}.toml")
    keys = {c.key for c in grid.cells}
    logged = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    done = [r for r in logged if r.get("status") == "done"]
    assert done, f"{log}: no finished cell"
    missing = [r["label"] for r in done if r["key"] not in keys]
    assert missing == [], f"{log}: finished cells the grid no longer expands to"


def test_a_moved_cell_module_keys_by_its_old_name_and_is_refused_by_it(tmp_path, monkeypatch):
    for old, new in MOVED_CELLS.items():
        assert cell_key_name(new) == old
    monkeypatch.chdir(tmp_path)
    Path("g.toml").write_text('[sweep]\nname = "g"\ncell = "eval.sweep.robustness"\n'
                              '[[datasets]]\nenv = "synthetic"\nn = 10\n[grid]\nseed = [0]\n')
    from prefdata.common.errors import PrefDataError
    with pytest.raises(PrefDataError, match="is now 'bench.cells.robustness'"):
        read_grid("g.toml")
