"""examples/external-learner, the template for a new method, installed from outside as a user would
(``pip install``; here into a folder of its own on PYTHONPATH, so this environment stays as it was)
and run through its own tests: reward-train and reward-eval find it by name, nothing in this
repository changed."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "external-learner"


def test_the_example_package_installs_and_passes_its_own_tests(tmp_path):
    site = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                        "--target", str(site), str(EXAMPLE)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert list(site.glob("prefdata_disagree-*.dist-info"))
    env = {**os.environ, "PYTHONPATH": str(site)}
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(EXAMPLE / "tests")],
                       cwd=tmp_path, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "3 passed" in r.stdout
    # one cell of `reward-bench quick` on it (its first seed, one corruption), paired with the committed learners
    r = subprocess.run(["reward-bench", "quick", "--learner", "disagree", "--seeds", "1", "--teacher", "gap,eps=0.2",
                        "--out", "bench", "--json"], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert report["cells"] == 1 and report["reproduction"] is None  # no committed cells of its own
    assert "pebble" in {row["baseline"] for row in report["comparisons"]}
