"""The real cell (reward_learning.train, then eval.evaluate) on a tiny grid: one and two local
workers and Ray tasks give byte-identical tables (each engine runs some cells of its own, beside the
others adopted from the one-worker run, so a cell it got wrong changes the table)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from bench.grid import read_grid
from bench.run import adopt_results, run_sweep

GRID = """
[sweep]
name = "engines"

[[datasets]]
env = "synthetic"
n = 96
episodes = 4
heldout = 6
segment_length = 8
env_options = { obs_dim = 4, episode_length = 40 }

[grid]
teacher = ["mistake"]
mixup = ["none", "beta=8"]
seed = [0, 1]

[train]
hidden = 16
layers = 2
members = 2
epochs = 2
batch = 32

[eval]
n_pairs = 100
"""


@pytest.fixture(scope="module")
def grid_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("grid") / "engines.toml"
    path.write_text(GRID)
    return path


@pytest.fixture(scope="module")
def local_one(grid_file):
    grid = read_grid(grid_file, out=grid_file.parent / "local1")
    return grid, run_sweep(grid, engine="local", workers=1)


@pytest.mark.slow
def test_real_cells_train_and_evaluate(local_one):
    grid, records = local_one
    assert [r["status"] for r in records.values()] == ["done"] * 4
    table = json.loads((grid.out / "table.json").read_text())
    assert {g["method"] for g in table["compare"]["groups"]} == {"none", "beta=8"}
    assert all(g["n_runs"] == 2 for g in table["compare"]["groups"])
    for row in table["rows"]:
        assert -1 <= row["metrics"]["spearman_episode"] <= 1 and 0 <= row["metrics"]["accuracy_oracle"] <= 1
    cell = grid.cells[0]
    run = grid.out / "cells" / cell.dirname / "work" / "run"
    config = json.loads((run / "config.json").read_text())
    assert config["config"]["threads"] == 1 and config["config"]["hidden"] == 16
    assert sorted(p.name for p in grid.out.glob("compare_*.png")) == [
        "compare_accuracy_oracle.png", "compare_ece.png", "compare_spearman_episode.png"]


def _adopted(grid_file: Path, local_one, name: str, seeds: tuple[int, ...], mixups: tuple[str, ...]):
    """A fresh folder of the grid with the cells of ``seeds`` x ``mixups`` adopted from the one-worker
    run, so the engine under test runs the others."""
    grid = read_grid(grid_file, out=grid_file.parent / name)
    kept = [c.key for c in grid.cells if c.axes["seed"] in seeds and c.axes["mixup"] in mixups]
    log = grid_file.parent / f"{name}-adopt.jsonl"
    log.write_text("".join(json.dumps({**local_one[1][k], "key": k}) + "\n" for k in kept))
    assert adopt_results(grid, log)["adopted"] == len(kept) > 0
    return grid, set(kept)


@pytest.mark.slow
def test_two_local_workers_give_the_same_table(grid_file, local_one):
    grid, adopted = _adopted(grid_file, local_one, "local2", seeds=(0,), mixups=("none", "beta=8"))
    records = run_sweep(grid, engine="local", workers=2)  # two cells, one for each worker
    ran = {k: r for k, r in records.items() if k not in adopted}
    assert len(ran) == 2 and all("adopted_from" not in r for r in ran.values())
    assert (grid.out / "table.json").read_bytes() == (local_one[0].out / "table.json").read_bytes()
    assert (grid.out / "table.md").read_bytes() == (local_one[0].out / "table.md").read_bytes()


@pytest.mark.slow
def test_ray_gives_the_same_table(grid_file, local_one, monkeypatch):
    import ray  # the test extra installs it: this test never skips
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        grid, adopted = _adopted(grid_file, local_one, "ray", seeds=(0,), mixups=("none",))
        records = run_sweep(grid, engine="ray", workers=2)  # three cells: the third waits for a free slot
        assert ray.is_initialized()  # a Ray instance the caller started is left running
    finally:
        ray.shutdown()
    ran = [r for k, r in records.items() if k not in adopted]
    assert len(ran) == 3 and os.getpid() not in {r["pid"] for r in ran}  # the cells ran in Ray workers
    assert (grid.out / "table.json").read_bytes() == (local_one[0].out / "table.json").read_bytes()
