"""The policy check's resolution per pool (docs/evaluation.md) from the policy-resolution grid's log.

    python datasets/policy_resolution_table.py [RESULTS.jsonl ...]
        (default: docs/results/policy-resolution/results.jsonl; several logs are read together, so
        that seeds of one pool from two grids pair up, e.g. policy-resolution-screen and -seeds)

Per dataset of the grid (a task and a pool mix), over its seeds (each seed its own dataset): IQL's
score on the true reward and on a zero reward (mean and seed-to-seed standard deviation), and true
minus zero paired by seed (mean, 95% bootstrap interval over seeds), for each of the three scores a
cell records: the final evaluation, the mean of the last three, the best. The targets: true minus
zero at least 40, the true score's standard deviation at most 5.

Cells whose policy settings differ (``[policy]`` of their grid: standardised observations,
temperature, expectile, steps, ``keep_top``; temperature 0 with ``keep_top`` is %BC) are rows of their
own, the settings beside the pool's name (the column says IQL for all of them). A zero reward weighs
every transition exp(0) = 1 whatever the temperature, so a true-reward row at another temperature
pairs with the zero line of its other settings.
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
DEFAULTS = {"normalize_obs": False, "temperature": 3.0, "expectile": 0.7, "steps": 100000, "keep_top": 1.0}
LABELS = {"normalize_obs": lambda v: "standardised obs", "temperature": lambda v: f"temperature {v:g}",
          "expectile": lambda v: f"expectile {v:g}", "steps": lambda v: f"{v // 1000}k updates",
          "keep_top": lambda v: f"top {v:g} of the episodes"}


def settings(record: dict, *, ignore_temperature: bool = False) -> tuple[str, ...]:
    """The IQL settings of a cell that differ from the defaults, as labels."""
    policy = record.get("config", {}).get("policy", {})
    out = []
    for name, default in DEFAULTS.items():
        if ignore_temperature and name == "temperature":
            continue
        value = policy.get(name, default)
        if value != default:
            out.append(LABELS[name](value))
    return tuple(out)


def _fmt(values: np.ndarray) -> str:
    if not len(values):
        return "-"
    std = f"{values.std(ddof=1):.1f}" if len(values) > 1 else "-"
    return f"{values.mean():.1f} ({std})"


def table(paths: list[Path]) -> list[str]:
    true_lines: dict[tuple, dict[int, dict]] = {}
    zero_lines: dict[tuple, dict[int, dict]] = {}
    for _, record in done_records(paths, None):
        axes = record["axes"]
        learner, seed = axes["learner"], int(axes["seed"])
        if learner == "true":
            true_lines.setdefault((axes["dataset"], settings(record)), {})[seed] = record["metrics"]
        elif learner == "zero":
            zero_lines.setdefault((axes["dataset"], settings(record, ignore_temperature=True)), {})[seed] = \
                record["metrics"]
    lines = ["| pool | IQL | score | seeds | true: mean (std) | zero: mean (std) | true - zero [95% CI] | gap >= 40 "
             "| std <= 5 |",
             "|---|---|---|---:|---:|---:|---:|---|---|"]
    rng = np.random.default_rng(0)
    def plain_of(options: tuple) -> tuple:
        return tuple(o for o in options if not o.startswith("temperature"))

    matched = {(name, plain_of(options)) for name, options in true_lines}
    rows = list(true_lines) + [k for k in zero_lines if k not in matched]
    for name, options in rows:
        true = true_lines.get((name, options), {})
        zero = zero_lines.get((name, plain_of(options)), {})
        seeds = sorted(set(true) & set(zero))
        for key, label in SCORES:
            t = np.array([true[s][key] for s in sorted(true)], float)
            z = np.array([zero[s][key] for s in sorted(zero)], float)
            gap = np.array([true[s][key] - zero[s][key] for s in seeds], float)
            lo, hi = bootstrap_ci(gap, rng) if len(gap) > 1 else (np.nan, np.nan)
            t_std = t.std(ddof=1) if len(t) > 1 else np.nan
            interval = f" [{lo:.1f}, {hi:.1f}]" if len(gap) > 1 else ""
            lines.append(
                f"| {name} | {', '.join(options) or 'defaults'} | {label} | {len(seeds)} | {_fmt(t)} | {_fmt(z)} | "
                f"{f'{gap.mean():.1f}' if len(gap) else '-'}{interval} | "
                f"{'yes' if len(gap) and gap.mean() >= GAP else 'no'} | "
                f"{'yes' if np.isfinite(t_std) and t_std <= SPREAD else ('-' if len(t) < 2 else 'no')} |")
    return lines


def main() -> None:
    paths = [Path(a) for a in sys.argv[1:]] or [Path("docs/results/policy-resolution/results.jsonl")]
    print("\n".join(table(paths)))


if __name__ == "__main__":
    main()
