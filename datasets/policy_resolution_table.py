"""The policy check's resolution per pool (docs/evaluation.md) from the policy-resolution grid's log.

    python datasets/policy_resolution_table.py [RESULTS.jsonl ...]
        (default: docs/results/policy-resolution/results.jsonl; several logs are read together, so
        that seeds of one pool from two grids pair up, e.g. policy-resolution-screen and -seeds)

Per dataset of the grid (a task and a pool mix), over its seeds (each seed its own dataset): IQL's
score on the true reward and on a zero reward (mean and seed-to-seed standard deviation), and true
minus zero paired by seed (mean, 95% bootstrap interval over seeds), for each of the three scores a
cell records: the final evaluation, the mean of the last three, the best. The targets: true minus
zero at least 40, the true score's standard deviation at most 5.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from eval.results_log import done_records  # noqa: E402
from eval.stats import bootstrap_ci  # noqa: E402

SCORES = (("policy_score_last3", "last 3"), ("policy_score", "final"), ("policy_best_score", "best"))
GAP, SPREAD = 40.0, 5.0


def table(paths: list[Path]) -> list[str]:
    cells: dict[str, dict[str, dict[int, dict]]] = {}
    for _, record in done_records(paths, None):
        axes = record["axes"]
        cells.setdefault(axes["dataset"], {}).setdefault(axes["learner"], {})[int(axes["seed"])] = record["metrics"]
    lines = ["| pool | score | seeds | true: mean (std) | zero: mean (std) | true - zero [95% CI] | gap >= 40 | std <= 5 |",
             "|---|---|---:|---:|---:|---:|---|---|"]
    rng = np.random.default_rng(0)
    for name, by_learner in cells.items():
        true, zero = by_learner.get("true", {}), by_learner.get("zero", {})
        seeds = sorted(set(true) & set(zero))
        for key, label in SCORES:
            t = np.array([true[s][key] for s in sorted(true)], float)
            z = np.array([zero[s][key] for s in sorted(zero)], float)
            gap = np.array([true[s][key] - zero[s][key] for s in seeds], float)
            lo, hi = bootstrap_ci(gap, rng) if len(gap) > 1 else (np.nan, np.nan)
            t_std = t.std(ddof=1) if len(t) > 1 else np.nan
            lines.append(
                f"| {name} | {label} | {len(seeds)} | {t.mean():.1f} ({t_std:.1f}) | "
                f"{z.mean():.1f} ({z.std(ddof=1) if len(z) > 1 else np.nan:.1f}) | "
                f"{gap.mean() if len(gap) else np.nan:.1f} [{lo:.1f}, {hi:.1f}] | "
                f"{'yes' if len(gap) and gap.mean() >= GAP else 'no'} | "
                f"{'yes' if np.isfinite(t_std) and t_std <= SPREAD else 'no'} |")
    return lines


def main() -> None:
    paths = [Path(a) for a in sys.argv[1:]] or [Path("docs/results/policy-resolution/results.jsonl")]
    print("\n".join(table(paths)))


if __name__ == "__main__":
    main()
