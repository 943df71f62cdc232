"""File size and read throughput of the quick-start dataset, a baseline checkout against this one.

    python benchmarks/file_size.py --baseline-root /path/to/other/checkout [--episodes 100 --heldout 100]
                                   [--repeats 5] [--json]

Runs ``prefdata generate --env walker --n 1000 --teacher mistake`` with the baseline's code, then twice
with this checkout's (the two must give the same bytes), and prints for both files the size of every
episode-store array, the time to load the pool (MB/s of decompressed arrays) and the rate of random
128-pair batch reads. Reads alternate between the two files and medians are reported: the machine is
shared. Both files are read with this checkout's reader, which also shows that it reads the old layout.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from prefdata.format import file_hash, load  # noqa: E402 (after the path set-up, to run without installing)


def generate(root: Path, out: Path, episodes: int, heldout: int) -> float:
    """Wall seconds of the quick-start command run with ``root``'s code."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    cmd = [sys.executable, "-m", "prefdata.cli", "generate", "--env", "walker", "--n", "1000", "--teacher",
           "mistake", "--episodes", str(episodes), "--heldout", str(heldout), "--out", out.name]
    out.parent.mkdir()
    start = time.perf_counter()
    result = subprocess.run(cmd, cwd=out.parent, env=env, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise SystemExit(f"generate with {root} failed: {result.stderr.strip()}")
    return time.perf_counter() - start


def stored_mb(path: Path) -> dict[str, float]:
    """Stored (compressed) MB of every dataset in the file, by path."""
    sizes: dict[str, float] = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: sizes.__setitem__(name, obj.id.get_storage_size() / 1e6)
                     if isinstance(obj, h5py.Dataset) else None)
    return sizes


def read_pool(path: Path) -> float:
    """MB/s of decompressed pool arrays, opening the file and loading its pool."""
    start = time.perf_counter()
    with load(path) as ds:
        pool = ds.pool
        raw = sum(a.nbytes for a in (pool.obs, pool.act, pool.reward, pool.physics) if a is not None)
    return raw / 1e6 / (time.perf_counter() - start)


def read_batches(path: Path, batches: int = 200, size: int = 128) -> float:
    """Pairs/s of random batch reads (obs, act, reward, labels) from an opened dataset."""
    rng = np.random.default_rng(0)
    with load(path) as ds:
        ds.pair_arrays(np.arange(1))  # loads the pool and pair table once, as training does
        start = time.perf_counter()
        for _ in range(batches):
            ds.pair_arrays(rng.integers(len(ds), size=size))
    return batches * size / (time.perf_counter() - start)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline-root", required=True, type=Path, help="a checkout with the code to compare against")
    p.add_argument("--episodes", type=int, default=100, help="pool episodes (the quick start: 100)")
    p.add_argument("--heldout", type=int, default=100, help="held-out episodes (the quick start: 100)")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        # The same relative name in three folders: the file records its command line.
        base, ours, again = (Path(tmp, name, "walker.h5") for name in ("baseline", "ours", "again"))
        wall = {"baseline": generate(args.baseline_root.resolve(), base, args.episodes, args.heldout),
                "ours": generate(ROOT, ours, args.episodes, args.heldout)}
        generate(ROOT, again, args.episodes, args.heldout)
        pool_rate: dict[str, list[float]] = {"baseline": [], "ours": []}
        batch_rate: dict[str, list[float]] = {"baseline": [], "ours": []}
        for _ in range(args.repeats):
            for name, path in (("baseline", base), ("ours", ours)):
                pool_rate[name].append(read_pool(path))
                batch_rate[name].append(read_batches(path))
        report = {
            "command": f"prefdata generate --env walker --n 1000 --teacher mistake --episodes {args.episodes} "
                       f"--heldout {args.heldout}",
            "same_bytes_twice": file_hash(ours) == file_hash(again),
            "files": {name: {"mb": round(path.stat().st_size / 1e6, 2), "generate_s": round(wall[name], 1),
                             "pool_read_mb_per_s": round(float(np.median(pool_rate[name])), 1),
                             "batch_read_pairs_per_s": round(float(np.median(batch_rate[name]))),
                             "arrays_mb": {k: round(v, 2) for k, v in stored_mb(path).items() if v > 0.05}}
                      for name, path in (("baseline", base), ("ours", ours))},
        }
    b, o = report["files"]["baseline"], report["files"]["ours"]
    report["ratios"] = {"size": round(o["mb"] / b["mb"], 3),
                        "pool_read": round(o["pool_read_mb_per_s"] / b["pool_read_mb_per_s"], 3),
                        "batch_read": round(o["batch_read_pairs_per_s"] / b["batch_read_pairs_per_s"], 3)}
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(report["command"])
    for name in ("baseline", "ours"):
        f = report["files"][name]
        print(f"{name:<9} {f['mb']:>7.2f} MB  generate {f['generate_s']:>6.1f} s  pool read {f['pool_read_mb_per_s']:>7.1f} MB/s"
              f"  batch read {f['batch_read_pairs_per_s']:>7} pairs/s")
        print("          " + ", ".join(f"{k} {v}" for k, v in f["arrays_mb"].items()))
    r = report["ratios"]
    print(f"ours / baseline: size {r['size']}, pool read {r['pool_read']}, batch read {r['batch_read']}; "
          f"same bytes twice: {report['same_bytes_twice']}")


if __name__ == "__main__":
    main()
