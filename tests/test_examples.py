"""The examples run as a user runs them: from an empty folder, with a relative output path."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.slow
def test_the_python_quick_start_trains_evaluates_and_compares(tmp_path):
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa")}
    proc = subprocess.run([sys.executable, str(EXAMPLES / "quickstart.py"), "--out", "runs/q"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.splitlines()
    assert lines[0].strip().startswith("none: Spearman") and lines[1].strip().startswith("beta=8: Spearman")
    assert lines[2].startswith("MCP minus PEBBLE: Spearman ")
    for name in ("walker-mistake.h5", "reward-none/summary.json", "reward-beta=8/summary.json"):
        assert (tmp_path / "runs" / "q" / name).is_file()
