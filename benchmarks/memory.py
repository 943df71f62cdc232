"""Peak memory and time of generation and training against the number of pairs, a baseline checkout
against this one.

    python benchmarks/memory.py --baseline-root /path/to/other/checkout [--pairs 1e4,1e5,1e6,1e7]
                                [--baseline-max 1e6] [--env synthetic] [--train-steps 50] [--json]

For every N: ``prefdata generate --env ENV --n N --teacher mistake`` and then ``reward-train`` for
``--train-steps`` gradient steps (one thread; 0: none) on that file, each in its own process, first with the
baseline's code and then with this checkout's. Peak memory is the child's maximum resident set size
(``wait4``); time is wall time. The baseline is skipped above ``--baseline-max`` pairs (the issue's
10M baseline needs about 14 GB). The two files of one N must hold the same bytes: that is checked and
printed too.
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

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from prefdata.format import file_hash  # noqa: E402 (after the path set-up, to run without installing)


def measure(cmd: list[str], root: Path, cwd: Path) -> dict:
    """Wall seconds and peak RSS (MB) of one command run with ``root``'s code."""
    env = {**os.environ, "PYTHONPATH": str(root), "OMP_NUM_THREADS": "1"}
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    stderr = proc.stderr.read().decode() if proc.stderr else ""
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} with {root} failed: {stderr.strip()[-2000:]}")
    return {"s": round(wall, 1), "peak_mb": round(usage.ru_maxrss / 1024)}  # ru_maxrss: KiB on Linux


def run_root(root: Path, folder: Path, env_name: str, n: int, train_steps: int) -> dict:
    folder.mkdir(parents=True)
    out = {"generate": measure([sys.executable, "-m", "prefdata.cli", "generate", "--env", env_name, "--n", str(n),
                                "--teacher", "mistake", "--out", "data.h5"], root, folder),
           "hash": file_hash(folder / "data.h5")}
    if train_steps:
        out["train"] = measure([sys.executable, "-m", "reward_learning.cli", "data.h5", "--out", "run", "--epochs",
                                "1", "--max-steps", str(train_steps), "--threads", "1"], root, folder)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline-root", required=True, type=Path)
    p.add_argument("--pairs", default="1e4,1e5,1e6,1e7")
    p.add_argument("--baseline-max", type=float, default=1e6)
    p.add_argument("--env", default="synthetic")
    p.add_argument("--train-steps", type=int, default=50, help="0: measure generation only")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(float(x)) for x in args.pairs.split(",")):
            row: dict = {"pairs": n}
            if n <= args.baseline_max:
                row["baseline"] = run_root(args.baseline_root.resolve(), Path(tmp, f"base-{n}"), args.env, n,
                                           args.train_steps)
            row["ours"] = run_root(ROOT, Path(tmp, f"ours-{n}"), args.env, n, args.train_steps)
            if "baseline" in row:
                row["same_file"] = row["baseline"].pop("hash") == row["ours"]["hash"]
            row["ours"].pop("hash")
            rows.append(row)
            if not args.json:
                print_row(row, args.env, args.train_steps)
    if args.json:
        print(json.dumps(rows, indent=2))


def print_row(row: dict, env_name: str, steps: int) -> None:
    parts = [f"{env_name} {row['pairs']:>9} pairs"]
    for stage in [s for s in ("generate", "train") if s in row["ours"]]:
        o = row["ours"][stage]
        text = f"{stage}: ours {o['peak_mb']:>6} MB {o['s']:>6} s"
        if "baseline" in row:
            b = row["baseline"][stage]
            text += f" | baseline {b['peak_mb']:>6} MB {b['s']:>6} s | memory x{o['peak_mb'] / b['peak_mb']:.2f}"
        parts.append(text)
    if "same_file" in row:
        parts.append(f"same file: {row['same_file']}")
    print("  ".join(parts) + f"  ({steps} train steps)", flush=True)


if __name__ == "__main__":
    main()
