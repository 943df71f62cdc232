"""``reward-eval policy`` through the console script: a tiny run end to end, resume equals the
uninterrupted run, and bad input refused before any work."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import load_file

pytestmark = pytest.mark.slow


def sh(*cmd, cwd):
    return subprocess.run(list(cmd), cwd=cwd, capture_output=True, text=True)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("policy")
    r = sh("prefdata", "generate", "--env", "cheetah", "--n", "60", "--teacher", "oracle", "--episodes", "4",
           "--heldout", "2", "--out", "c.h5", cwd=d)
    assert r.returncode == 0, r.stderr
    r = sh("reward-train", "c.h5", "--out", "rm", "--hidden", "16", "--layers", "1", "--epochs", "2", cwd=d)
    assert r.returncode == 0, r.stderr
    return d


ARGS = ("--steps", "60", "--eval-every", "30", "--eval-episodes", "1")


@pytest.fixture(scope="module")
def true_run(work):
    """One finished run on the true reward, which the tests below only read: its summary (--json)."""
    r = sh("reward-eval", "policy", "--reward", "true", "--dataset", "c.h5", "--out", "ref-true", *ARGS, "--json",
           cwd=work)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_tiny_run_end_to_end_and_resume_equals_uninterrupted(work):
    r = sh("reward-eval", "policy", "rm", "--dataset", "c.h5", "--out", "full", *ARGS, "--json", cwd=work)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["done"] and summary["steps"] == 60 and summary["reward"] == "learned"
    assert (work / "full" / "curve.png").stat().st_size > 0
    rows = (work / "full" / "curve.csv").read_text().splitlines()
    assert rows[0].startswith("step,return_mean") and len(rows) == 3
    r = sh("reward-eval", "policy", "rm", "--dataset", "c.h5", "--out", "cut", *ARGS, "--pause-after", "40", cwd=work)
    assert r.returncode == 0 and "paused at update 40" in r.stdout, r.stderr
    assert not (work / "cut" / "summary.json").exists() and (work / "cut" / "INCOMPLETE").exists()
    r = sh("reward-eval", "policy", "rm", "--dataset", "c.h5", "--out", "cut", *ARGS, "--resume", cwd=work)
    assert r.returncode == 0, r.stderr
    a, b = load_file(str(work / "full" / "policy.safetensors")), load_file(str(work / "cut" / "policy.safetensors"))
    assert a.keys() == b.keys() and all((a[k] == b[k]).all() for k in a)
    full, cut = (json.loads((work / d / "summary.json").read_text()) for d in ("full", "cut"))
    assert full["final_score"] == cut["final_score"] and full["final_return"] == cut["final_return"]


def test_a_compiled_run_resumes_compiled_and_never_eagerly(work):
    """--compile (inductor graphs of the IQL update): a compiled run paused at 40 updates resumes with
    --compile to its end; resuming it without --compile is refused, naming the setting (exit 2)."""
    r = sh("reward-eval", "policy", "--reward", "true", "--dataset", "c.h5", "--out", "ccut", *ARGS, "--compile",
           "--pause-after", "40", cwd=work)
    assert r.returncode == 0 and "paused at update 40" in r.stdout, r.stderr
    r = sh("reward-eval", "policy", "--reward", "true", "--dataset", "c.h5", "--out", "ccut", *ARGS, "--resume", cwd=work)
    assert r.returncode == 2 and "compile" in r.stderr and "Traceback" not in r.stderr
    r = sh("reward-eval", "policy", "--reward", "true", "--dataset", "c.h5", "--out", "ccut", *ARGS, "--compile",
           "--resume", "--json", cwd=work)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["steps"] == 60
    assert json.loads((work / "ccut" / "config.json").read_text())["identity"]["compile"] is True


def test_reference_rewards_need_no_run_and_zero_is_not_true(work, true_run):
    r = sh("reward-eval", "policy", "--reward", "zero", "--dataset", "c.h5", "--out", "ref-zero", *ARGS, "--json",
           cwd=work)
    assert r.returncode == 0, r.stderr
    scores = {"true": true_run["reference"], "zero": json.loads(r.stdout)["reference"]}
    assert true_run["reward"] == "true" and json.loads(r.stdout)["reward"] == "zero"
    assert scores["true"]["best"] > scores["true"]["random"]


def test_percent_bc_trains_on_the_top_episodes_with_every_weight_one(work):
    """--keep-top 0.5 --temperature 0 (50% BC): half the pool's episodes, the best by the true return,
    and an actor whose advantage weights are all exp(0) = 1."""
    r = sh("reward-eval", "policy", "--reward", "true", "--dataset", "c.h5", "--out", "pbc", *ARGS, "--keep-top", "0.5",
           "--temperature", "0", "--json", cwd=work)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    from prefdata.format import load

    with load(work / "c.h5") as ds:
        episodes = len(ds.pool.offsets) - 1
    assert summary["keep_top"] == 0.5 and summary["episodes_kept"] == -(-episodes // 2)
    import csv

    rows = list(csv.DictReader(open(work / "pbc" / "curve.csv")))
    assert [float(row["mean_weight"]) for row in rows] == [1.0] * len(rows)
    identity = json.loads((work / "pbc" / "config.json").read_text())["identity"]
    assert identity["keep_top"] == 0.5 and identity["temperature"] == 0.0
    from prefdata.rl.iql import load_offline_agent

    assert load_offline_agent(work / "pbc" / "agent.safetensors")["meta"]["critics_trained"] is False


@pytest.mark.parametrize("args, message", [
    (("--dataset", "c.h5", "--out", "x"), "needs a reward-train run"),
    (("rm", "--reward", "true", "--dataset", "c.h5", "--out", "x"), "takes no RUN"),
    (("rm", "--dataset", "missing.h5", "--out", "x"), "no such file"),
    (("c.h5", "--dataset", "c.h5", "--out", "x"), "c.h5"),
    (("--reward", "true", "--dataset", "c.h5", "--out", "x", "--eval-episodes", "4", "--final-episodes", "2"),
     "--final-episodes must be 0 (off) or at least --eval-episodes (4)"),
    (("--reward", "true", "--dataset", "c.h5", "--out", "x", "--keep-top", "0"), "--keep-top must be a number in (0, 1]"),
    (("--reward", "true", "--dataset", "c.h5", "--out", "x", "--train-critics"), "--train-critics needs --temperature 0"),
])
def test_bad_input_is_one_line_and_writes_nothing(work, args, message):
    r = sh("reward-eval", "policy", *args, cwd=work)
    assert r.returncode == 2 and message in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not (work / "x").exists()


def test_a_grid_policy_table_gives_cells_their_iql_score(work):
    """[policy] in a grid: resolved once (defaults filled), absent from cells of grids without it (their
    keys stay), and the cell's downstream metric is the IQL score of its reward, resumable."""
    from bench.cells.default import resolve
    from eval.policy import policy_metrics, policy_settings
    from prefdata.common.errors import PrefDataError

    settings = policy_settings({"steps": 40, "eval_every": 40, "eval_episodes": 1})
    assert settings["steps"] == 40 and settings["expectile"] == 0.7 and settings["hidden"] == [256, 256]
    assert "policy" not in resolve({"seed": 0}) and resolve({"seed": 0, "policy": {"steps": 40}})["policy"]["steps"] == 40
    with pytest.raises(PrefDataError, match="does not know"):
        policy_settings({"stepz": 1})
    first = policy_metrics(work / "c.h5", work / "rm", work / "cell-policy", settings, seed=0)
    again = policy_metrics(work / "c.h5", work / "rm", work / "cell-policy", settings, seed=0)
    assert set(first) == {"policy_score", "policy_best_score", "policy_score_last3", "policy_return"}
    assert first == again


def test_the_reference_lines_run_as_learners_of_a_grid_on_the_cells_own_data(work):
    """``learner = "true" | "zero" | "oracle"`` in a robustness grid: the policy check's references on
    the cell's dataset (so they pair with the learners by seed); true and zero train no reward and
    need a [policy] table; oracle trains PEBBLE on the same queries labelled by the oracle."""
    from bench.cells.robustness import resolve, run
    from prefdata.common.errors import PrefDataError
    from prefdata.format import PreferenceDataset

    policy = {"steps": 40, "eval_every": 40, "eval_episodes": 1, "hidden": [16, 16]}
    small = {"seed": 0, "hidden": 16, "layers": 1, "epochs": 2}
    with pytest.raises(PrefDataError, match="needs a \\[policy\\] table"):
        resolve({**small, "learner": "true"})
    true = run(work / "c.h5", resolve({**small, "learner": "true", "policy": policy}), work / "cell-true")
    zero = run(work / "c.h5", resolve({**small, "learner": "zero", "policy": policy}), work / "cell-zero")
    assert set(true) == set(zero) == {"policy_score", "policy_best_score", "policy_score_last3", "policy_return"}
    assert not (work / "cell-true" / "run").exists()  # no reward trained for a reference line
    assert json.loads((work / "cell-zero" / "policy" / "summary.json").read_text())["reward"] == "zero"
    oracle = run(work / "c.h5", resolve({**small, "learner": "oracle", "policy": policy}), work / "cell-oracle")
    assert "spearman_episode" in oracle and "policy_score" in oracle
    with PreferenceDataset(work / "cell-oracle" / "oracle.h5") as ds, PreferenceDataset(work / "c.h5") as src:
        assert (ds.table.label == ds.table.oracle_label).all() and len(ds) == len(src)
        assert (ds.table.seg == src.table.seg).all()


def test_oracle_n_reference_learns_from_n_fresh_oracle_pairs_of_the_same_pool(work):
    """``learner = "oracle-N"``: PEBBLE on N new uniform queries of the cell's own pool and held-out
    episodes (regenerated from the dataset's recipe and checked equal), every label the oracle's."""
    from bench.cells.robustness import resolve, run
    from prefdata.common.errors import PrefDataError
    from prefdata.format import PreferenceDataset

    policy = {"steps": 20, "eval_every": 20, "eval_episodes": 1, "hidden": [16, 16]}
    small = {"seed": 0, "hidden": 16, "layers": 1, "epochs": 2}
    metrics = run(work / "c.h5", resolve({**small, "learner": "oracle-30", "policy": policy}), work / "cell-oracle30")
    assert "spearman_episode" in metrics and "policy_score_last3" in metrics
    with PreferenceDataset(work / "cell-oracle30" / "oracle-30.h5") as ds, PreferenceDataset(work / "c.h5") as src:
        assert len(ds) + ds.attrs["n_skipped"] == 30 and (ds.table.label == ds.table.oracle_label).all()
        for split in ("pool", "heldout"):
            assert (getattr(ds, split).obs == getattr(src, split).obs).all()
    with pytest.raises(PrefDataError, match="oracle-N takes a positive number"):
        resolve({**small, "learner": "oracle-0"})


GRID = """
[sweep]
name = "per-seed"
out = "sweep"
cell = "bench.cells.robustness"

[[datasets]]
env = "cheetah"
n = 20
episodes = 2
heldout = 1

[grid]
teacher = ["mistake,eps=0.2"]
seed = [0, 1]
learner = ["true", "zero", "oracle-20"]
data_seed = ["seed"]

[train]
hidden = 16
layers = 1
epochs = 2

[eval]
n_pairs = 20

[policy]
steps = 10
eval_every = 10
keep_top = 0.5
eval_episodes = 1
hidden = [16, 16]
"""


def test_a_per_seed_policy_grid_draws_a_dataset_a_seed_and_its_references_cover_every_seed(tmp_path):
    """``data_seed = ["seed"]``: each seed generates its own pool, queries and labels; the reference
    lines (true, zero, oracle-N) run on every seed, on that seed's dataset."""
    from prefdata.format import PreferenceDataset

    (tmp_path / "grid.toml").write_text(GRID)
    r = sh("reward-sweep", "grid.toml", "--workers", "1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    records = [json.loads(x) for x in (tmp_path / "sweep" / "results.jsonl").read_text().splitlines()]
    done = [x for x in records if x["status"] == "done"]
    assert len(done) == 6
    by_seed: dict = {}
    for x in done:
        by_seed.setdefault(x["axes"]["seed"], {})[x["axes"]["learner"]] = x
    assert set(by_seed) == {0, 1}
    for cells in by_seed.values():
        assert set(cells) == {"true", "zero", "oracle-20"}  # every reference on every seed
        assert len({c["dataset"]["key"] for c in cells.values()}) == 1  # all on the seed's own dataset
        assert all("policy_score_last3" in c["metrics"] for c in cells.values())
    files = {seed: cells["true"]["dataset_file"] for seed, cells in by_seed.items()}
    assert by_seed[0]["true"]["dataset"]["key"] != by_seed[1]["true"]["dataset"]["key"]
    with PreferenceDataset(tmp_path / files[0]) as a, PreferenceDataset(tmp_path / files[1]) as b:
        assert a.attrs["seed"] != b.attrs["seed"] and not np.array_equal(a.pool.obs, b.pool.obs)
    # the registered rescore of a grid's finished cells, found from its log (policy_rescore --sweep)
    r = sh(sys.executable, "-m", "bench.reports.policy_rescore", "--sweep", "sweep", "--episodes", "1", "--out",
           "rescore.json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = json.loads((tmp_path / "rescore.json").read_text())["rows"]
    assert len(rows) == 6 and all(row["same_as_the_curve"] for row in rows)
    assert {Path(row["run"]).name[-12:] for row in rows} == {x["key"][:12] for x in done}
    # --update, for a grid run across machines: rows kept, cells here rescored, cells on neither listed
    (tmp_path / "part.json").write_text(json.dumps({"rows": [rows[0], rows[2], rows[3]]}))
    away, adopted = Path(rows[4]["run"]), Path(rows[5]["run"])
    (tmp_path / away).rename(tmp_path / "away")  # its folder was on another machine
    (tmp_path / adopted / "work").rename(tmp_path / "adopted-work")  # as `reward-sweep adopt` leaves a cell
    r = sh(sys.executable, "-m", "bench.reports.policy_rescore", "--sweep", "sweep", "--episodes", "1", "--update",
           "--out", "part.json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "3 rows kept from part.json, 1 cells rescored here, 2 finished cells with neither" in r.stdout
    updated = json.loads((tmp_path / "part.json").read_text())
    assert updated["rows"] == rows[:4]  # the log's order; the rescored row bit for bit
    label = {x["key"][:12]: x["label"] for x in done}
    assert updated["missing"] == [label[away.name[-12:]], label[adopted.name[-12:]]]
    assert updated["summary"]["runs"] == 4
    before = (tmp_path / "part.json").read_bytes()
    for args, message in ((("--episodes", "2"), "holds rows on [1] episodes, not --episodes 2"),
                          (("--episodes", "1", "--sweep", "other"), "no results.jsonl"), ((), "--update needs --sweep and --out")):
        cmd = [sys.executable, "-m", "bench.reports.policy_rescore", "--update", "--out", "part.json", *args]
        if not args:
            cmd = [sys.executable, "-m", "bench.reports.policy_rescore", "--update", "away", "--episodes", "1"]
        elif "--sweep" not in args:
            cmd += ["--sweep", "sweep"]
        r = sh(*cmd, cwd=tmp_path)
        assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert (tmp_path / "part.json").read_bytes() == before
    (tmp_path / "away").rename(tmp_path / away)
    (tmp_path / "adopted-work").rename(tmp_path / adopted / "work")
    # what a --keep-top cell trained on (datasets/policy_check_kept.py): the learned rewards' cells, one
    # of the two episodes each, selected as the training selected them (the script checks the count)
    root = Path(__file__).resolve().parents[1]
    r = sh(sys.executable, str(root / "datasets" / "policy_check_kept.py"), "sweep", "--json", "kept.json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    kept = json.loads((tmp_path / "kept.json").read_text())["rows"]
    assert [(x["learner"], x["seed"], x["kept"]) for x in kept] == [("oracle-20", 0, 1), ("oracle-20", 1, 1)]
    assert all(x["expert_share"] in (0.0, 1.0) and x["true_top_share"] in (0.0, 1.0) for x in kept)
    # a cell whose runs were on another machine: refused in one line before any pool is read, or left out
    (cell,) = (tmp_path / "sweep" / "cells").glob(f"*-{by_seed[1]['oracle-20']['key'][:12]}")
    (cell / "work").rename(tmp_path / "elsewhere")
    before = (tmp_path / "kept.json").read_bytes()
    r = sh(sys.executable, str(root / "datasets" / "policy_check_kept.py"), "sweep", "--json", "kept.json", cwd=tmp_path)
    assert r.returncode == 2 and "1 of 2 finished cells" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert (tmp_path / "kept.json").read_bytes() == before
    r = sh(sys.executable, str(root / "datasets" / "policy_check_kept.py"), "sweep", "--present-only", "--json", "kept.json",
           cwd=tmp_path)
    assert r.returncode == 0 and "1 finished cells left out" in r.stdout, r.stderr
    assert [x["seed"] for x in json.loads((tmp_path / "kept.json").read_text())["rows"]] == [0]
    (tmp_path / "elsewhere").rename(cell / "work")


def test_a_finished_runs_final_policy_rescored_on_more_episodes(work, true_run):
    """bench.reports.policy_rescore: the first episodes are the run's own, so they give its final
    score again, bit for bit; an unfinished folder is refused before any episode runs. A run with
    --final-episodes records the same many-episode score itself, and only then holds the option in
    its identity."""
    assert "final_episodes" not in json.loads((work / "ref-true" / "config.json").read_text())["identity"]
    r = sh("reward-eval", "policy", "--reward", "true", "--dataset", "c.h5", "--out", "rs3", *ARGS, "--final-episodes",
           "3", "--json", cwd=work)
    assert r.returncode == 0, r.stderr
    many = json.loads(r.stdout)
    assert json.loads((work / "rs3" / "config.json").read_text())["identity"]["final_episodes"] == 3
    r = sh(sys.executable, "-m", "bench.reports.policy_rescore", "ref-true", "--episodes", "3", "--out", "rescore.json", cwd=work)
    assert r.returncode == 0, r.stderr
    report = json.loads((work / "rescore.json").read_text())
    (row,) = report["rows"]
    summary = json.loads((work / "ref-true" / "summary.json").read_text())
    assert row["same_as_the_curve"] and row["final_score_again"] == summary["final_score"]
    assert row["episodes"] == 3 and np.isfinite(row["score"]) and report["summary"]["runs"] == 1
    assert many["final_episodes"] == 3 and many["final_score"] == summary["final_score"]  # the same run, bit for bit
    assert many["final_score_many"] == row["score"]
    r = sh(sys.executable, "-m", "bench.reports.policy_rescore", "--sweep", "sweep", "--episodes", "3", cwd=work)
    assert r.returncode == 2 and "no results.jsonl and cells/ there" in r.stderr
    (work / "half").mkdir()
    r = sh(sys.executable, "-m", "bench.reports.policy_rescore", "ref-true", "half", "--episodes", "3", cwd=work)
    assert r.returncode == 2 and "half holds no finished reward-eval policy run" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_the_cheetah_diagnostics_read_a_finished_run_and_its_pool(work, true_run):
    """datasets/cheetah_flips.py and datasets/cheetah_iql_values.py (docs/evaluation.md) on a tiny
    cheetah run: each behaviour of the pool and the run's policy get their flipped share, and every
    group of transitions its values and its share of the weight mass, the shares summing to 1."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    r = sh(sys.executable, str(root / "datasets" / "cheetah_flips.py"), "--dataset", "c.h5", "--run", "ref-true",
           "--episodes", "1", cwd=work)
    assert r.returncode == 0, r.stderr
    assert "of the steps" in r.stdout and "ref-true: return" in r.stdout and "flipped" in r.stdout
    r = sh(sys.executable, str(root / "datasets" / "cheetah_iql_values.py"), "ref-true", cwd=work)
    assert r.returncode == 0, r.stderr
    rows = [line.split() for line in r.stdout.splitlines()[2:]]
    assert rows and sum(float(row[-1].rstrip("%")) for row in rows) == pytest.approx(100, abs=0.3)
