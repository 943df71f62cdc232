"""The README's main command, run as a user runs it (the console script, from an empty folder), writes
the same bytes the toolkit wrote before its modules were moved: the expected sha256 is recorded per
machine kind, since rollouts go through the CPU's BLAS kernels and a file from another kind of CPU
differs in its last bits. On a machine kind with no recorded hash the test runs the command twice
and requires identical bytes (determinism), and says which key is missing."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
from pathlib import Path

import pytest

from prefdata.common.machine import machine_kind

FIXTURE = Path(__file__).parent / "fixtures" / "quickstart-sha256.json"
COMMAND = ["prefdata", "generate", "--env", "walker", "--n", "1000", "--teacher", "mistake"]
OUTPUT = Path("datasets") / "walker-mistake-n1000-seed0.h5"


def _generate(folder: Path) -> str:
    folder.mkdir()
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa")}
    subprocess.run(COMMAND, cwd=folder, env=env, check=True, capture_output=True, timeout=900)
    return hashlib.sha256((folder / OUTPUT).read_bytes()).hexdigest()


@pytest.mark.slow
def test_the_quick_start_file_keeps_its_bytes(tmp_path):
    recorded = json.loads(FIXTURE.read_text())
    assert recorded["command"] == " ".join(COMMAND)
    digest = _generate(tmp_path / "first")
    kind = machine_kind()
    if kind in recorded["sha256"]:
        assert digest == recorded["sha256"][kind], f"the quick-start file changed on {kind}"
    else:
        assert _generate(tmp_path / "second") == digest, f"two runs differ (no hash recorded for {kind})"
