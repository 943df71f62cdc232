"""What ``compile = true`` gives a whole online run, not only its SAC update: ``pebble-finetune`` on
walker from scratch with the settings of ``datasets/grids/online-baselines-256-walker.toml``: SAC
2 x 256, a 3 x 256 reward, 70 queries a feedback round every 10k steps and 10 evaluation episodes, over
``--steps`` environment steps, eager and compiled, each run in a process of its own, alternating in ``--rounds``
rounds (the order rotating). The wall time includes the compilation, as a grid cell pays it.

    PYTHONPATH=. python benchmarks/online_compile.py --steps 12000 --rounds 2

Prints each run's wall time, the medians and the ratio eager / compiled.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from prefdata.common.machine import cpu_name

SETTINGS = ["--env", "walker", "--teacher", "mistake", "--feedback", "700", "--queries", "70", "--interval", "10000",
            "--sac-hidden", "256,256", "--reward-hidden", "256", "--eval-episodes", "10", "--seed", "0",
            "--threads", "1", "--no-progress", "--json"]


def one(steps: int, compiled: bool, out: Path) -> float:
    cmd = ["pebble-finetune", *SETTINGS, "--steps", str(steps), "--eval-every", str(steps // 2),
           "--checkpoint-every", str(steps), "--out", str(out), "--compile" if compiled else "--no-compile"]
    start = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if r.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed:\n{r.stderr[-2000:]}")
    return wall


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=12000)
    p.add_argument("--rounds", type=int, default=2)
    args = p.parse_args(argv)
    print(f"{cpu_name()}; walker from scratch, {args.steps} steps, one thread a process")
    times: dict[bool, list[float]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for compiled in ((False, True) if r % 2 == 0 else (True, False)):
                wall = one(args.steps, compiled, Path(tmp) / f"run-{r}-{int(compiled)}")
                times[compiled].append(wall)
                print(f"round {r}: {'compiled' if compiled else 'eager   '} {wall:7.1f} s")
    eager, compiled = statistics.median(times[False]), statistics.median(times[True])
    print(f"median: eager {eager:.1f} s, compiled {compiled:.1f} s; ratio eager / compiled {eager / compiled:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
