"""``reward-bench``: a learner scored against the committed baselines in one command, as a user runs
it from an empty folder: its datasets checked against the committed hashes before any training, its
cells paired by seed with every committed learner's, resumable, and the committed PEBBLE cells
reproduced (to the difference the report states). Then examples/external-learner, the template for a
new method, installed from outside as a user would (``pip install``; here into a folder of its own on
PYTHONPATH, so this environment stays as it was), run through its own tests and one quick-suite cell:
reward-train, reward-eval and reward-bench find it by name, nothing in this repository changed."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ARGS = ("reward-bench", "quick", "--learner", "pebble", "--seeds", "1", "--teacher", "mistake,eps=0.2", "--out",
        "bench", "--json")
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "external-learner"


def sh(*cmd, cwd, env=None):
    return subprocess.run(list(cmd), cwd=cwd, capture_output=True, text=True, env=env)


@pytest.fixture(scope="module")
def pebble_bench(tmp_path_factory):
    """One quick-suite cell of PEBBLE from an empty folder; the plug-in's cell below reuses its pool
    (the rollouts), as a second reward-bench run into the same folder would."""
    folder = tmp_path_factory.mktemp("quick")
    return folder, sh(*ARGS, cwd=folder)


def test_quick_suite_pairs_with_the_committed_cells_resumes_and_stops_on_other_data(pebble_bench, monkeypatch):
    tmp_path, r = pebble_bench
    args = ARGS
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert report["cells"] == 1 and report["learner"] == "pebble" and report["cpu"]
    assert set(report["datasets"]) == {"walker-mistake,eps=0.2-seed0"}
    assert all(v == "verified" or v.startswith("not verified") for v in report["datasets"].values())
    rows = report["comparisons"]
    baselines = {x["baseline"] for x in rows}
    assert baselines == {"mcp", "smooth,alpha=0.039", "gce", "coteach", "rime"}  # every committed learner but itself
    assert len(rows) == len(baselines) * 3 and all("p_holm" in x and x["n"] == 1 for x in rows)
    rep = report["reproduction"]
    assert rep["cells"] == 1 and rep["max_abs_difference"] < 0.05  # the same learner on the same data
    # the committed log records no CPU: the verdict is the stated tolerance's, and says which it is
    assert not rep["same_cpu"] and rep["verdict"].startswith(
        "reproduced within" if rep["max_abs_difference"] <= rep["tolerance"] else "NOT reproduced")
    assert (tmp_path / "bench" / "report.md").read_text().startswith("# reward-bench quick: pebble")
    again = sh(*args, cwd=tmp_path)
    assert again.returncode == 0, again.stderr  # resumed: the cell is done, nothing retrained
    assert json.loads(again.stdout)["comparisons"] == rows

    from bench import suite
    from prefdata.common.errors import PrefDataError
    from prefdata.common.machine import machine_kind

    wrong = {"quick": {"robustness-walker": {machine_kind(): {"walker-mistake,eps=0.2-seed0": "0" * 64}}}}
    (tmp_path / "sha256.json").write_text(json.dumps(wrong))
    monkeypatch.setattr(suite, "HASHES", tmp_path / "sha256.json")
    with pytest.raises(PrefDataError, match=r"walker-mistake,eps=0.2-seed0 has sha256 .*, the committed one 0000"):
        suite.run_bench("quick", "mcp", tmp_path / "bench", seeds=1, teachers=("mistake,eps=0.2",))  # cached data
    assert not list((tmp_path / "bench" / "robustness-walker" / "cells").glob("*learner=mcp*"))  # nothing trained


def test_the_example_plug_in_installs_passes_its_own_tests_and_runs_a_cell(pebble_bench, tmp_path):
    site = tmp_path / "site"
    r = sh(sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation", "--target", str(site),
           str(EXAMPLE), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert list(site.glob("prefdata_disagree-*.dist-info"))
    env = {**os.environ, "PYTHONPATH": str(site)}
    r = sh(sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(EXAMPLE / "tests"), cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "3 passed" in r.stdout
    # one cell of `reward-bench quick` on it (its first seed, one corruption), paired with the committed learners;
    # the rollouts are the PEBBLE run's pool, copied, so only the labels and the cell are new
    pools = tmp_path / "bench" / "robustness-walker" / "datasets"
    pools.mkdir(parents=True)
    for pool in (pebble_bench[0] / "bench" / "robustness-walker" / "datasets").glob("pool-*.h5"):
        shutil.copy(pool, pools / pool.name)
    r = sh("reward-bench", "quick", "--learner", "disagree", "--seeds", "1", "--teacher", "gap,eps=0.2", "--out", "bench",
           "--json", cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert report["cells"] == 1 and report["reproduction"] is None  # no committed cells of its own
    (name, verdict), = report["datasets"].items()  # the copied pool gives the committed bytes where a hash is recorded
    assert name == "walker-gap,eps=0.2-seed0" and (verdict == "verified" or verdict.startswith("not verified"))
    assert "pebble" in {row["baseline"] for row in report["comparisons"]}


@pytest.mark.parametrize("args, message", [
    (["nosuch", "--learner", "pebble"], "invalid choice"),
    (["quick", "--learner", "nosuchmethod"], "unknown method 'nosuchmethod'"),
    (["quick", "--learner", "pebble", "--teacher", "oracle"], "the suite's corruptions are"),
])
def test_bad_input_is_one_line_before_any_work(tmp_path, args, message):
    r = sh("reward-bench", *args, "--out", "bench", cwd=tmp_path)
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "bench").exists()
