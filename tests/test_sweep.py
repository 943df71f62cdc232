"""reward-sweep: grid expansion, the local engine, resuming, failures, the command line."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

from bench.cli import main
from bench.grid import parse_grid, read_grid
from bench.run import RESULT, cell_dir, load_records, run_sweep
from prefdata.common.errors import PrefDataError
from tests import sweep_toy_cell

ROOT = Path(__file__).resolve().parents[1]

TOY = """
[sweep]
name = "toy"
cell = "tests.sweep_toy_cell"

[[datasets]]
env = "synthetic"
n = 48
episodes = 3
heldout = 2
segment_length = 10
env_options = {{ episode_length = 40 }}

[grid]
teacher = {teachers}
seed = {seeds}

[train]
steps = 8
"""


TEACHERS = ("oracle", "mistake,eps_mistake=0.3")


def toy_grid(tmp_path: Path, seeds=(0, 1), name="grid.toml", teachers=TEACHERS) -> Path:
    path = tmp_path / name
    path.write_text(TOY.format(seeds=list(seeds), teachers=json.dumps(list(teachers))))
    return path


def test_grid_expands_the_product_in_file_order(tmp_path):
    grid = read_grid(toy_grid(tmp_path, seeds=(0, 1, 2)), out=tmp_path / "out")
    assert [(c.axes["teacher"], c.axes["seed"]) for c in grid.cells] == [
        (t, s) for t in ("oracle", "mistake,eps_mistake=0.3") for s in (0, 1, 2)]
    assert len({c.key for c in grid.cells}) == 6
    # Both teachers label one pool: the same pool key, different dataset keys.
    assert len({c.dataset.pool.key for c in grid.cells}) == 1
    assert len({c.dataset.key for c in grid.cells}) == 2
    assert grid.cells[0].config == {**sweep_toy_cell.resolve({}), "steps": 8, "seed": 0}


def test_cell_identity_ignores_other_cells(tmp_path):
    """Adding a seed leaves the existing cells' keys (and so their folders) as they were."""
    small = read_grid(toy_grid(tmp_path, seeds=(0,)), out=tmp_path / "out")
    big = read_grid(toy_grid(tmp_path, seeds=(0, 1), name="big.toml"), out=tmp_path / "out")
    assert {c.key for c in small.cells} < {c.key for c in big.cells}


@pytest.mark.parametrize("doc, message", [
    ({"datasets": []}, "no datasets"),
    ({"datasets": [{"env": "synthetic", "path": "x.h5"}]}, "exactly one of"),
    ({"datasets": [{"path": "missing.h5"}]}, "does not exist"),
    ({"datasets": [{"env": "synthetic", "colour": 1}]}, "unknown key"),
    ({"datasets": [{"env": "synthetic", "n": 0}]}, "n must be"),
    ({"datasets": [{"env": "synthetic"}], "grid": {"seed": 3}}, "non-empty list"),
    ({"datasets": [{"env": "synthetic"}], "grid": {"teacher": ["nonsense"]}}, "teacher"),
    ({"datasets": [{"env": "synthetic"}], "grid": {"seed": [0, 0]}}, "identical"),
    ({"datasets": [{"env": "synthetic"}], "grid": {"colour": [1]}}, "unknown setting"),
    ({"datasets": [{"env": "synthetic"}], "grid": {"seed": [0]}, "train": {"seed": 1}}, "both fixed"),
    ({"datasets": [{"env": "synthetic"}], "sweep": {"cell": "no.such.module"}}, "cannot import"),
])
def test_bad_grids_are_named(tmp_path, doc, message):
    doc = {"sweep": {"cell": "tests.sweep_toy_cell", **doc.pop("sweep", {})}, **doc}
    with pytest.raises(PrefDataError, match=message):
        parse_grid(doc, out=tmp_path)


def run_toy(tmp_path: Path, out: str, workers: int, seeds=(0, 1), teachers=TEACHERS):
    grid = read_grid(toy_grid(tmp_path, seeds, teachers=teachers), out=tmp_path / out)
    records = run_sweep(grid, engine="local", workers=workers)
    return grid, records


@pytest.mark.slow
def test_failing_cell_is_reported_and_the_others_finish(tmp_path, monkeypatch, capsys):
    path = toy_grid(tmp_path, seeds=(0, 1, 2))
    monkeypatch.setenv(sweep_toy_cell.FAIL, "1")
    assert main([str(path), "--out", str(tmp_path / "out"), "--workers", "2"]) == 1
    err = capsys.readouterr().err
    assert "told to fail on seed 1" in err
    grid = read_grid(path, out=tmp_path / "out")
    records = load_records(grid)
    status = [records[c.key]["status"] for c in grid.cells]
    assert status == ["done", "failed", "done"] * 2
    assert "told to fail on seed 1" in (grid.out / "table.md").read_text()
    rows = json.loads((grid.out / "table.json").read_text())["rows"]
    assert len(rows) == 4 and all(r["metrics"]["threads"] == 1 for r in rows)
    # The teachers differ, so the labels (and the fitted losses) differ: the table is not degenerate.
    assert rows[0]["metrics"]["final_loss"] != rows[2]["metrics"]["final_loss"]
    assert len(list((grid.out / "datasets").glob("*.h5"))) == 3  # one pool, two teachers
    failed = [c for c in grid.cells if records[c.key]["status"] == "failed"]
    assert "ValueError" in json.loads((cell_dir(grid, failed[0]) / "error.json").read_text())["traceback"]

    # Next run: only the failed cells run again, the done ones are left alone.
    monkeypatch.delenv(sweep_toy_cell.FAIL)
    before = {c.key: (cell_dir(grid, c) / RESULT).stat().st_mtime_ns for c in grid.cells if c not in failed}
    assert main([str(path), "--out", str(tmp_path / "out"), "--workers", "2", "--json"]) == 0
    after = {k: (cell_dir(grid, c) / RESULT).stat().st_mtime_ns for c in grid.cells for k in [c.key] if k in before}
    assert before == after
    assert all(r["status"] == "done" for r in load_records(grid).values())
    assert not (cell_dir(grid, failed[0]) / "error.json").exists()


@pytest.mark.slow
def test_reordering_the_axes_keeps_the_finished_cells(tmp_path, capsys):
    """Folder names follow the axis order, cell keys do not: a reordered grid finds its cells by key."""
    path = toy_grid(tmp_path, seeds=(0,), teachers=["oracle"])
    text = path.read_text()
    assert "seed = [0]\n" in text
    path.write_text(text.replace("seed = [0]\n", "seed = [0]\nlr = [0.05]\n"))
    out = tmp_path / "out"
    first = read_grid(path, out=out)
    run_sweep(first, workers=1)
    stamps = {c.key: (cell_dir(first, c) / RESULT).stat().st_mtime_ns for c in first.cells}
    swapped = tmp_path / "swapped.toml"
    swapped.write_text(text.replace("seed = [0]\n", "lr = [0.05]\nseed = [0]\n"))
    second = read_grid(swapped, out=out)
    assert list(second.cells[0].axes)[-2:] == ["lr", "seed"] and second.cells[0].label != first.cells[0].label
    assert {c.key for c in second.cells} == set(stamps)
    assert main(["status", str(swapped), "--out", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["done"] == 1
    run_sweep(second, workers=1)
    assert {c.key: (cell_dir(second, c) / RESULT).stat().st_mtime_ns for c in second.cells} == stamps
    assert len(list((out / "cells").iterdir())) == 1

    # Two folders with one key: which one holds the cell is not guessed, even when one has the name
    # the grid's order gives today.
    (out / "cells" / second.cells[0].dirname).mkdir()
    with pytest.raises(PrefDataError, match="share the key"):
        load_records(second)
    with pytest.raises(PrefDataError, match="share the key"):
        load_records(first)


@pytest.mark.slow
def test_a_worker_that_dies_fails_only_its_cell(tmp_path, monkeypatch):
    monkeypatch.setenv(sweep_toy_cell.CRASH, "0")
    grid, records = run_toy(tmp_path, "out", workers=2, seeds=(0, 1, 2), teachers=["oracle"])
    status = [records[c.key]["status"] for c in grid.cells]
    assert status == ["failed", "done", "done"]
    assert "worker process died" in records[grid.cells[0].key]["error"]


@pytest.mark.slow
def test_killed_sweep_resumes_without_redoing_finished_cells(tmp_path, capsys):
    path = toy_grid(tmp_path, seeds=(0, 1, 2))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "bench.cli", str(path), "--out", str(out), "--workers", "1"]
    env = {**os.environ, sweep_toy_cell.KILL_DRIVER: "2"}
    killed = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    assert killed.returncode == -9, killed.stderr  # the cell on seed 2 killed the sweep itself

    grid = read_grid(path, out=out)
    partial = load_records(grid)
    assert [partial[c.key]["status"] for c in grid.cells[:3]] == ["done", "done", "pending"]
    lines = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert [r["status"] for r in lines][:2] == ["done", "done"]  # partial results were written as it went
    assert main(["status", str(path), "--out", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["done"] == 2

    finished = grid.cells[:2]
    stamps = {c.key: (cell_dir(grid, c) / RESULT).stat().st_mtime_ns for c in finished}
    pids = {c.key: partial[c.key]["pid"] for c in finished}
    resumed = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    records = load_records(grid)
    assert all(r["status"] == "done" for r in records.values())
    assert {c.key: (cell_dir(grid, c) / RESULT).stat().st_mtime_ns for c in finished} == stamps
    assert {c.key: records[c.key]["pid"] for c in finished} == pids


def test_a_drained_sweep_finishes_its_cells_in_flight_and_starts_no_other(tmp_path, capsys):
    """``reward-sweep --drain-after``: once the time is up no dataset or cell starts; the cells in
    flight finish and are recorded; the rest stay pending, and the next run goes on from there."""
    path = toy_grid(tmp_path, seeds=(0, 1, 2))
    out = tmp_path / "out"
    assert main([str(path), "--out", str(out), "--workers", "2", "--drain-after", "0", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["drained"] and summary["pending"] == 6 and summary["done"] == 0
    assert not list(out.glob("datasets/*.h5"))  # not even a pool was generated
    grid = read_grid(path, out=out)
    # drained after the first result: with two workers the second cell was in flight, and finishes
    records = run_sweep(grid, workers=2, stop=lambda: len(list(out.glob(f"cells/*/{RESULT}"))) >= 1)
    assert sorted(r["status"] for r in records.values()) == ["done"] * 2 + ["pending"] * 4
    assert [records[c.key]["status"] for c in grid.cells][:2] == ["done", "done"]
    assert main([str(path), "--out", str(out), "--workers", "1", "--drain-after", "1h"]) == 0
    assert "--drain-after" not in capsys.readouterr().out  # it ran out of cells before its time was up
    assert all(r["status"] == "done" for r in load_records(grid).values())


def test_cli_bad_grid_exits_2_without_traceback(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[grid]\nseed = [0]\n")
    assert main([str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "no datasets" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()
    assert main([str(tmp_path / "missing.toml")]) == 2


def test_a_second_driver_on_the_same_sweep_is_refused(tmp_path):
    grid = read_grid(toy_grid(tmp_path), out=tmp_path / "out")
    grid.out.mkdir()
    (grid.out / ".lock").write_text(json.dumps({"host": platform.node(), "pid": os.getpid()}))
    with pytest.raises(PrefDataError, match="another reward-sweep"):
        run_sweep(grid)
    assert not (grid.out / "cells").exists()


def test_file_datasets_are_used_as_they_are_or_relabelled(tmp_path):
    from bench.data import dataset_path
    from prefdata.generate import GenerateConfig, generate
    from prefdata.synthetic import SyntheticSource
    from prefdata.teachers import Annotator, parse_teacher

    path = tmp_path / "mine.h5"
    generate(SyntheticSource(episode_length=30), GenerateConfig(
        n_pairs=20, annotators=[Annotator("oracle", parse_teacher("oracle"))], segment_length=5,
        n_pool_episodes=2, n_heldout=1), path)
    doc = {"sweep": {"cell": "tests.sweep_toy_cell"}, "datasets": [{"path": str(path)}], "grid": {"seed": [0, 1]}}
    as_is = parse_grid(doc, out=tmp_path / "a")
    assert [dataset_path(as_is.cache, c.dataset) for c in as_is.cells] == [path, path]
    doc["grid"]["teacher"] = ["mistake"]
    relabelled = parse_grid(doc, out=tmp_path / "b")
    assert all(dataset_path(relabelled.cache, c.dataset).parent == relabelled.cache for c in relabelled.cells)
    doc["grid"] = {"data_seed": [0, 1]}  # no teacher: the file's labels do not depend on a seed
    with pytest.raises(PrefDataError, match="identical"):
        parse_grid(doc, out=tmp_path / "c")


@pytest.mark.slow
def test_adopted_results_log_skips_its_done_cells_in_a_new_folder(tmp_path, capsys):
    """A results log committed from one checkout lets a fresh sweep folder skip the cells it holds."""
    path = toy_grid(tmp_path, seeds=(0, 1))
    first = read_grid(path, out=tmp_path / "first")
    run_sweep(first, workers=1)
    log = tmp_path / "committed.jsonl"
    lines = (first.out / "results.jsonl").read_text().splitlines()
    done_first = json.loads(lines[0])
    log.write_text(lines[0] + "\n" + json.dumps({**json.loads(lines[1]), "status": "pending"}) + "\n")

    out = tmp_path / "second"
    assert main(["adopt", str(path), str(log), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["adopted"], summary["done"], summary["pending"]) == (1, 1, len(first.cells) - 1)
    grid = read_grid(path, out=out)
    adopted = json.loads((cell_dir(grid, grid.cells[0]) / RESULT).read_text())
    assert adopted["adopted_from"] == str(log)
    assert adopted["metrics"] == done_first["metrics"] and adopted["pid"] == done_first["pid"]

    stamp = (cell_dir(grid, grid.cells[0]) / RESULT).stat().st_mtime_ns
    records = run_sweep(grid, workers=1)
    assert all(r["status"] == "done" for r in records.values())
    assert (cell_dir(grid, grid.cells[0]) / RESULT).stat().st_mtime_ns == stamp  # not run again
    assert records[grid.cells[1].key]["metrics"] == json.loads(lines[1])["metrics"]  # deterministic
    assert main(["adopt", str(path), str(log), "--out", str(out), "--json"]) == 0  # twice: nothing new
    assert json.loads(capsys.readouterr().out)["already_done"] == 1


def _done_log(grid, path: Path) -> Path:
    """A results log recording every cell of ``grid`` done, as a finished sweep writes it."""
    path.write_text("".join(json.dumps({"key": c.key, "label": c.label, "status": "done", "axes": c.axes,
                                        "dataset": {"key": c.dataset.key, "teacher": c.axes["teacher"]},
                                        "metrics": {"score": float(c.index)}}) + "\n"
                            for c in grid.cells))
    return path


def test_adopt_rerun_leaves_the_named_cells_to_run_again(tmp_path, capsys):
    """``--rerun AXIS=VALUE`` adopts every logged cell but those, which the next run trains again."""
    path = toy_grid(tmp_path, seeds=(0, 1))
    log = _done_log(read_grid(path, out=tmp_path / "x"), tmp_path / "committed.jsonl")
    out = tmp_path / "again"
    assert main(["adopt", str(path), str(log), "--out", str(out), "--rerun", "teacher=oracle", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["adopted"], summary["left_to_rerun"], summary["done"], summary["pending"]) == (2, 2, 2, 2)
    records = load_records(read_grid(path, out=out))
    assert {r["axes"]["teacher"] for r in records.values() if r["status"] == "pending"} == {"oracle"}
    assert all(r["adopted_from"] == str(log) for r in records.values() if r["status"] == "done")

    # A cell to train again that this folder holds with the logged result is refused: a rerun
    # into the folder that has the results would compare them with themselves.
    assert main(["adopt", str(path), str(log), "--out", str(out), "--rerun", "seed=0"]) == 2
    assert "is done in" in capsys.readouterr().err

    # Two pairs leave the cells matching either; a value may be written as the cell's label writes it.
    out2 = tmp_path / "both"
    assert main(["adopt", str(path), str(log), "--out", str(out2), "--rerun", "teacher=oracle",
                 "--rerun", "seed=1"]) == 0
    assert "3 left to run again" in capsys.readouterr().out
    assert [(r["axes"]["teacher"], r["axes"]["seed"]) for r in load_records(read_grid(path, out=out2)).values()
            if r["status"] == "done"] == [("mistake,eps_mistake=0.3", 0)]
    assert main(["adopt", str(path), str(log), "--out", str(tmp_path / "label"), "--rerun", "teacher=mistake_eps_mistake=0.3"]) == 0
    assert "2 left to run again" in capsys.readouterr().out


@pytest.mark.parametrize("flag, message", [("colour=red", "'colour' is not an axis of grid toy (its axes: dataset, teacher, seed)"),
                                           ("seed=7", "no cell of grid toy has seed '7' (its values: 0, 1)"),
                                           ("seed", "'seed' is not AXIS=VALUE")])
def test_adopt_refuses_a_rerun_that_names_no_cell_before_writing(tmp_path, capsys, flag, message):
    path = toy_grid(tmp_path)
    log = _done_log(read_grid(path, out=tmp_path / "x"), tmp_path / "committed.jsonl")
    try:
        code = main(["adopt", str(path), str(log), "--out", str(tmp_path / "out"), "--rerun", flag])
    except SystemExit as e:  # a usage error exits from inside argparse
        code = e.code
    assert code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("text, message", [("{not json\n", "bad.jsonl:1: not a JSON line"),
                                           ('{"status": "pending"}\n', "(record 1): no field key"),
                                           ('{"key": "k", "status": "done", "axes": {"seed": 0}, "dataset": {}}\n',
                                            "(record 1): no field metrics")])
def test_adopt_refuses_a_bad_log_before_writing(tmp_path, capsys, text, message):
    path = toy_grid(tmp_path)
    log = tmp_path / "bad.jsonl"
    log.write_text(text)
    assert main(["adopt", str(path), str(log), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
    assert main(["adopt", str(path), str(tmp_path / "missing.jsonl"), "--out", str(tmp_path / "out")]) == 2
    assert not (tmp_path / "out").exists()


def test_a_lock_that_names_nobody_is_taken_over_once_settled(tmp_path):
    """A driver killed (or stopped by a full disk) between creating its lock and writing it leaves an
    empty lock: the next driver takes it over once it is older than the settling time, and refuses
    it while it may be a driver starting that very moment."""
    import os
    import time

    from bench.run import LOCK, sweep_lock

    lock = tmp_path / LOCK
    lock.write_text("")
    with pytest.raises(PrefDataError, match="another reward-sweep"):
        with sweep_lock(tmp_path):
            pass
    old = time.time() - 60
    os.utime(lock, (old, old))
    with sweep_lock(tmp_path):
        assert json.loads(lock.read_text())["pid"] == os.getpid()
    assert not lock.exists()


def test_a_lock_whose_write_fails_is_not_left_behind(tmp_path, monkeypatch):
    from bench.run import LOCK, sweep_lock

    def no_room(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("bench.run.json.dump", no_room)
    with pytest.raises(OSError):
        with sweep_lock(tmp_path):
            pass
    assert not (tmp_path / LOCK).exists()
