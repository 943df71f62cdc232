"""Throughput of a sweep: one process running cell after cell on W threads (the baseline) versus
the local engine's W single-thread worker processes, on the same cells, in one run of this script.

    python benchmarks/sweep_workers.py [--cells 8] [--workers 2] [--epochs 20]

Each cell trains the paper's reward model (3 x 256, ensemble of 3, batch 128, MCP schedule) on a
synthetic dataset and evaluates it. The datasets are built before either timing starts. Prints the
wall time of both, cells per second and the ratio; the engine's time includes starting its workers.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import tomllib

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout, not installed

GRID = """
[sweep]
name = "bench"

[[datasets]]
env = "synthetic"
n = 500
episodes = 20
heldout = 20

[grid]
mixup = ["none", "beta=8"]
seed = {seeds}

[train]
schedule = "mcp"
epochs = {epochs}

[eval]
n_pairs = 500
"""


def baseline(grid, threads: int) -> float:
    """Every cell in this process, one after another, PyTorch on ``threads`` threads."""
    from bench.data import ensure_dataset
    from eval.evaluation import EvalConfig, evaluate
    from reward_learning.trainer import TrainConfig, train

    start = time.perf_counter()
    for cell in grid.cells:
        dataset = ensure_dataset(grid.cache, cell.dataset)
        config = TrainConfig(**{**cell.config["train"], "threads": threads})
        run = train(dataset, config, grid.out / "baseline" / cell.dirname)
        evaluate(run, dataset, EvalConfig(**cell.config["eval"]))
    return time.perf_counter() - start


def engine(grid, workers: int) -> float:
    from bench.run import run_sweep

    start = time.perf_counter()
    records = run_sweep(grid, engine="local", workers=workers)
    elapsed = time.perf_counter() - start
    failed = [r["error"] for r in records.values() if r["status"] != "done"]
    if failed:
        raise SystemExit(f"cells failed: {failed}")
    return elapsed


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cells", type=int, default=8, help="cells (an even number: two methods x seeds)")
    p.add_argument("--workers", type=int, default=2, help="threads of the baseline, workers of the engine")
    p.add_argument("--epochs", type=int, default=20, help="MCP schedule epochs per cell")
    args = p.parse_args()

    from bench.data import ensure_dataset
    from bench.grid import parse_grid

    with tempfile.TemporaryDirectory() as tmp:
        doc = tomllib.loads(GRID.format(seeds=list(range(args.cells // 2)), epochs=args.epochs))
        grid = parse_grid(doc, out=Path(tmp) / "sweep")
        for cell in grid.cells:
            ensure_dataset(grid.cache, cell.dataset)
        base = baseline(grid, args.workers)
        ours = engine(grid, args.workers)
    n = len(grid.cells)
    print(f"{n} cells, epochs {args.epochs}")
    print(f"baseline: one process, {args.workers} threads : {base:7.1f} s  {n / base:.3f} cells/s")
    print(f"local engine: {args.workers} x 1-thread workers : {ours:7.1f} s  {n / ours:.3f} cells/s")
    print(f"speed-up of the engine: {base / ours:.2f}x")


if __name__ == "__main__":
    main()
