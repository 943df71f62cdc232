"""Where a policy grid's curves flatten: the check's resolution (true minus zero, paired by seed, and
the true line's seed-to-seed spread) had its runs been scored at an earlier evaluation.

    python -m bench.reports.policy_stop SWEEP_DIR [--last 3]

``SWEEP_DIR``: a sweep folder whose cells ran ``reward-eval policy`` (``cells/*/work/policy``). For
every finished cell of the ``true`` and ``zero`` reference lines it reads the curve (``curve.csv``)
and, at each evaluation from the ``last``-th on, the mean of the ``last`` evaluations up to it (the
registered ``policy_score_last3`` at the final one). Printed per evaluation step: the true line's
mean and standard deviation over its seeds, the zero line's mean, the mean gap over the seeds both
have, and the share of the run's updates spent by then.

It reads a run that went on, not one that stopped: the actor's learning rate follows a cosine
schedule over the run's whole length, so at 60k of 100k updates it is still higher than a 60k-update
run's would be at its end. The table says how far the curves had come, not what a shorter run gives.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from prefdata.common.errors import PrefDataError

LINES = ("true", "zero")


def read_curves(sweep: Path) -> dict[str, dict[int, list[tuple[int, float]]]]:
    """{learner: {seed: [(step, score), ...]}} of the finished true and zero cells of a sweep folder."""
    cells = sweep / "cells"
    if not cells.is_dir():
        raise PrefDataError(f"{sweep}: no cells folder; give a sweep's folder (runs/sweeps/NAME)")
    curves: dict[str, dict[int, list[tuple[int, float]]]] = {line: {} for line in LINES}
    datasets: set[str] = set()
    for cell in sorted(cells.iterdir()):
        policy = cell / "work" / "policy"
        if not (cell / "cell.json").is_file() or not (policy / "summary.json").is_file():
            continue
        try:
            axes = json.loads((cell / "cell.json").read_text())["axes"]
            with open(policy / "curve.csv", newline="") as f:
                rows = [(int(r["step"]), float(r["score"])) for r in csv.DictReader(f)]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise PrefDataError(f"{cell}: its cell.json or curve.csv cannot be read ({type(e).__name__}: {e})") from None
        if axes.get("learner") in LINES:
            datasets.add(str(axes.get("dataset")))
            curves[axes["learner"]][int(axes["seed"])] = rows
    if len(datasets) > 1:
        raise PrefDataError(f"{sweep}: its cells train on several datasets ({', '.join(sorted(datasets))}); "
                            "the table reads one policy grid of one task")
    return curves


def table(curves: dict[str, dict[int, list[tuple[int, float]]]], last: int = 3) -> list[str]:
    true, zero = curves["true"], curves["zero"]
    if len(true) < 2:
        raise PrefDataError(f"the sweep has {len(true)} finished true-reward cells; the spread needs 2")
    steps = [s for s, _ in next(iter(true.values()))]
    if any([s for s, _ in c] != steps for c in (*true.values(), *zero.values())):
        raise PrefDataError("the cells' curves are evaluated at different steps")
    paired = sorted(set(true) & set(zero))
    if len(steps) < last:
        raise PrefDataError(f"the curves have {len(steps)} evaluations, fewer than --last {last}")

    def at(curve: list[tuple[int, float]], i: int) -> float:
        return float(np.mean([v for _, v in curve[i - last + 1:i + 1]]))

    lines = [f"| scored at (updates) | share of the run | true: mean | true: sd ({len(true)} seeds) | "
             f"zero: mean ({len(zero)} seeds) | true - zero ({len(paired)} paired seeds) |",
             "|---:|---:|---:|---:|---:|---:|"]
    for i in range(last - 1, len(steps)):
        t = np.array([at(c, i) for c in true.values()])
        z = np.array([at(c, i) for c in zero.values()])
        gap = np.array([at(true[s], i) - at(zero[s], i) for s in paired])
        lines.append(f"| {steps[i]} | {steps[i] / steps[-1]:.0%} | {t.mean():.1f} | {t.std(ddof=1):.1f} | "
                     f"{f'{z.mean():.1f}' if len(z) else '-'} | {f'{gap.mean():.1f}' if len(gap) else '-'} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.reports.policy_stop", description=__doc__.split("\n\n")[0])
    p.add_argument("sweep", type=Path, help="a sweep folder (runs/sweeps/NAME)")
    p.add_argument("--last", type=int, default=3, help="evaluations averaged (default 3, the registered score)")
    args = p.parse_args(argv)
    try:
        if args.last < 1:
            raise PrefDataError(f"--last must be >= 1, got {args.last}")
        print("\n".join(table(read_curves(args.sweep), args.last)))
    except PrefDataError as e:
        print(f"policy_stop: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
