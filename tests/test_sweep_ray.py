"""reward-sweep --engine ray: the same cells as Ray tasks give the same table as local workers."""

from __future__ import annotations

import json
import os

import pytest

from reward_learning.sweep import run_sweep
from reward_learning.sweep_grid import read_grid
from tests.test_sweep import toy_grid

ray = pytest.importorskip("ray", reason="the ray extra is not installed: pip install -e '.[ray]'")


def test_ray_and_local_give_identical_tables(tmp_path, monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    path = toy_grid(tmp_path, seeds=(0, 1))
    local = read_grid(path, out=tmp_path / "local")
    run_sweep(local, engine="local", workers=2)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = read_grid(path, out=tmp_path / "ray")
        records = run_sweep(remote, engine="ray", workers=2)
        assert ray.is_initialized()  # a session the caller started is left running
    finally:
        ray.shutdown()
    assert all(r["status"] == "done" for r in records.values())
    assert os.getpid() not in {r["pid"] for r in records.values()}  # cells ran in Ray workers
    assert (local.out / "table.json").read_bytes() == (remote.out / "table.json").read_bytes()
    table = json.loads((remote.out / "table.json").read_text())
    assert table["status"]["done"] == 4 and all(r["metrics"]["threads"] == 1 for r in table["rows"])
