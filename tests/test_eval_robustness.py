"""Smoke test of benchmarks/robustness.py on a tiny synthetic grid: it runs, resumes, reports."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _module():
    spec = importlib.util.spec_from_file_location("robustness", ROOT / "benchmarks" / "robustness.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["robustness"] = mod  # dataclasses and the worker processes look it up by name
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_tiny_grid_runs_resumes_and_reports(tmp_path):
    mod = _module()
    args = ["--envs", "synthetic", "--eps", "0,0.2", "--seeds", "2", "--n-pairs", "60", "--pool-episodes", "3",
            "--heldout", "6", "--hidden", "8", "--epochs", "2", "--eval-pairs", "100", "--out", str(tmp_path / "g")]
    assert mod.main(args) == 0
    lines = [json.loads(x) for x in (tmp_path / "g" / "results.jsonl").read_text().splitlines()]
    assert len(lines) == 8 and len({r["cell"] for r in lines}) == 8
    by_cell = {r["cell"]: r for r in lines}
    a, b = by_cell["synthetic/eps=0/seed=1/pebble"], by_cell["synthetic/eps=0.2/seed=1/mcp"]
    assert a["method"] == "none" and b["method"] == "beta=8"
    # every eps of one seed shares the held-out episodes, so the true returns are identical
    assert a["episodes"]["true_return"] == b["episodes"]["true_return"]
    assert a["accuracy_labels_true_reward"] == 1.0 and b["accuracy_labels_true_reward"] < 0.95
    # a second invocation finds every cell done and runs nothing
    assert mod.main(args) == 0
    assert len((tmp_path / "g" / "results.jsonl").read_text().splitlines()) == 8
    report = tmp_path / "results.md"
    assert mod.main(["--out", str(tmp_path / "g"), "--report-only", "--report", str(report),
                     "--figures", str(tmp_path / "fig")]) == 0
    text = report.read_text()
    assert "| synthetic | 0.2 | 2 |" in text and "MCP − PEBBLE" in text
    assert (tmp_path / "fig" / "robustness_spearman_episode.png").exists()
