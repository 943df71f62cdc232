"""datasets/build_zoo.py: which snapshots of a run the zoo keeps, and which run a task's come from."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def build_zoo():
    spec = importlib.util.spec_from_file_location("build_zoo", ROOT / "datasets" / "build_zoo.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def snapshots(returns, success=None):
    success = success or [0.0] * len(returns)
    return [{"train_step": 1000 * i, "eval_return": r, "eval_success": s, "file": f"snapshots/x-step{1000 * i}"}
            for i, (r, s) in enumerate(zip(returns, success))]


def test_choose_keeps_first_best_and_eight_spread(build_zoo):
    runs = snapshots([float(r) for r in range(0, 1001, 25)])  # 41 snapshots, 0 to 1000 evenly
    kept = build_zoo.choose(runs)
    steps = [s["train_step"] for s in kept]
    assert steps[0] == 0 and steps[-1] == 40000
    assert len(kept) >= build_zoo.MIN_KEPT
    assert build_zoo.largest_gap(kept) <= build_zoo.MAX_GAP
    assert steps == sorted(steps)


def test_choose_fills_gaps_beyond_the_eight_while_a_snapshot_lies_inside_them(build_zoo):
    # Eight evenly spaced targets leave 200-wide gaps (20% of the best); the three snapshots inside them
    # are added, so every snapshot is kept and no gap is over 10%.
    kept = build_zoo.choose(snapshots([float(r) for r in range(0, 1001, 100)]))
    assert len(kept) == 11
    assert build_zoo.largest_gap(kept) == pytest.approx(0.10)


def test_choose_states_a_jump_no_snapshot_can_fill(build_zoo):
    # A jump from 200 to 400 and two more of 250 with nothing inside: the gap left is 25% of the best.
    kept = build_zoo.choose(snapshots([0, 50, 100, 150, 200, 400, 650, 900, 950, 1000]))
    assert {400, 650} <= {s["eval_return"] for s in kept}
    assert build_zoo.largest_gap(kept) == pytest.approx(0.25)


def test_choose_never_keeps_a_snapshot_after_the_best_unless_it_is_the_most_successful(build_zoo):
    runs = snapshots([0, 300, 600, 1000, 500, 990], success=[0, 0, 0, 0.6, 0.2, 0.9])
    kept = {s["train_step"] for s in build_zoo.choose(runs)}
    assert 3000 in kept and 5000 in kept  # the best return, the most successful
    assert 4000 not in kept


def test_largest_gap_is_a_share_of_the_best(build_zoo):
    assert build_zoo.largest_gap(snapshots([0, 100, 400])) == pytest.approx(0.75)
    assert build_zoo.largest_gap(snapshots([5])) == 0.0


def test_task_run_prefers_a_finished_dense_rerun_then_the_expert_run(build_zoo, tmp_path, monkeypatch):
    monkeypatch.setattr(build_zoo, "RUNS", tmp_path)
    assert build_zoo.task_run("walker") == tmp_path / "walker"
    for name in ("walker-expert", "walker-dense"):
        (tmp_path / name).mkdir()
    assert build_zoo.task_run("walker") == tmp_path / "walker"  # folders without snapshots do not count
    (tmp_path / "walker-expert" / "snapshots.json").write_text(json.dumps([]))
    assert build_zoo.task_run("walker") == tmp_path / "walker-expert"
    (tmp_path / "walker-dense" / "snapshots.json").write_text(json.dumps([]))
    (tmp_path / "walker-dense" / "INCOMPLETE").write_text("training")
    assert build_zoo.task_run("walker") == tmp_path / "walker-expert"  # a rerun still training does not take over
    (tmp_path / "walker-dense" / "INCOMPLETE").unlink()
    (tmp_path / "walker-dense" / "summary.json").write_text(json.dumps({"done": True}))
    assert build_zoo.task_run("walker") == tmp_path / "walker-dense"


def write_run(folder: Path, rows: list[tuple[int, float]], **config) -> None:
    folder.mkdir(parents=True)
    (folder / "snapshots.json").write_text(json.dumps([
        {"train_step": step, "eval_return": r, "eval_return_std": 1.0, "eval_success": 0.0,
         "file": f"snapshots/walker-step{step}.safetensors"} for step, r in rows]))
    settings = {"env": "walker", "seed": 0, "steps": rows[-1][0], "n_snapshots": len(rows), "out": str(folder),
                "sac": {"hidden": [256, 256], "batch_size": 256}}
    (folder / "config.json").write_text(json.dumps({**settings, **config}))


def test_a_replay_fills_the_run_between_its_snapshots(build_zoo, tmp_path, monkeypatch):
    monkeypatch.setattr(build_zoo, "RUNS", tmp_path)
    write_run(tmp_path / "walker-dense", [(0, 10.0), (5000, 300.0), (10000, 700.0)])
    (tmp_path / "walker-dense" / "summary.json").write_text("{}")
    write_run(tmp_path / "walker-fine", [(0, 10.0), (4000, 250.0), (5000, 300.0), (6000, 420.0), (7000, 560.0)])
    run, merged, notes = build_zoo.task_snapshots("walker")
    assert run == tmp_path / "walker-dense"
    assert [s["train_step"] for s in merged] == [0, 4000, 5000, 6000, 7000, 10000]
    assert merged[2]["source"] == run / "snapshots/walker-step5000.safetensors"  # the run's own file
    assert merged[3]["source"] == tmp_path / "walker-fine" / "snapshots/walker-step6000.safetensors"
    assert len(notes) == 1
    assert "3 more steps (4000 to 7000)" in notes[0] and "every 1000 steps" in notes[0] and "whose 1 snapshots" in notes[0]


@pytest.mark.parametrize("replay_rows, config, match", [
    ([(0, 10.0), (4000, 250.0), (5000, 301.0)], {}, "evaluate"),  # a shared step that evaluates differently
    ([(0, 10.0), (4000, 250.0)], {}, "shares no trained step"),  # step 0 alone proves nothing
    ([(0, 10.0), (4000, 250.0), (5000, 300.0)], {"sac": {"hidden": [64, 64], "batch_size": 256}}, "sac differ"),
])
def test_a_replay_that_may_not_be_one_is_refused(build_zoo, tmp_path, monkeypatch, replay_rows, config, match):
    monkeypatch.setattr(build_zoo, "RUNS", tmp_path)
    write_run(tmp_path / "walker-expert", [(0, 10.0), (5000, 300.0)])
    write_run(tmp_path / "walker-fine", replay_rows, **config)
    with pytest.raises(SystemExit, match=match):
        build_zoo.task_snapshots("walker")
