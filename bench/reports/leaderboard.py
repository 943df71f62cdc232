"""The leaderboard: every learner on every task, corruption and network size of the committed
robustness logs (and of any reward-bench log added), with the seeds' mean and 95% bootstrap
interval of the headline metrics.

    python -m bench.reports.leaderboard --out docs/leaderboard.md [--add DIR/PART/results.jsonl ...]

Regenerating it from the same logs gives the same bytes (tests/test_leaderboard.py). Rows are
grouped by task, members and corruption, and sorted within a group by the mean Spearman of
held-out episode returns; a learner's seeds are its cells' seeds (each its own dataset).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from eval.registry import metric as declared

ROOT = Path(__file__).resolve().parents[2]
LOGS = ("docs/results/robustness-walker/results.jsonl", "docs/results/robustness-door-open/results.jsonl",
        "docs/results/robustness-256-walker/results.jsonl", "docs/results/robustness-256-door-open/results.jsonl",
        "docs/results/noise-256-walker/results.jsonl")
"""The committed logs the leaderboard reads, relative to the checkout."""
METRICS = ("spearman_episode", "accuracy_oracle", "ece")
REPORTS = ("docs/results/reward-bench-quick-pebble/report.json",)
"""Committed reward-bench reports of a learner among the baselines: what a suite costs and how closely
it reproduces the committed cells."""


def _members(record: dict) -> str:
    train = record.get("config", {}).get("train", {})
    return f"{train.get('layers', '?')} x {train.get('hidden', '?')}"


def rows(paths: Sequence[Path]) -> list[dict]:
    from eval.results_log import done_records
    from eval.stats import bootstrap_ci, stream

    groups: dict[tuple, dict[int, dict]] = {}
    for _, r in done_records(list(paths), None):
        a = r["axes"]
        key = (a["dataset"], _members(r), a["teacher"], str(a.get("learner", a.get("method", "?"))))
        groups.setdefault(key, {})[int(a["seed"])] = r["metrics"]
    out = []
    for (task, members, teacher, learner), by_seed in groups.items():
        row: dict = {"task": task, "members": members, "teacher": teacher, "learner": learner, "seeds": len(by_seed)}
        for m in METRICS:
            x = np.array([v.get(m, math.nan) for _, v in sorted(by_seed.items())], float)
            x = x[np.isfinite(x)]
            lo, hi = bootstrap_ci(x, stream("leaderboard", task, members, teacher, learner, m))
            row[m] = (float(x.mean()) if len(x) else math.nan, lo, hi)
        out.append(row)
    out.sort(key=lambda r: (r["task"], r["members"], r["teacher"], -r["spearman_episode"][0], r["learner"]))
    return out


def markdown(table: list[dict], sources: Sequence[str]) -> str:
    lines = ["# Leaderboard: robust reward learning offline", "",
             "Written by `python -m bench.reports.leaderboard --out docs/leaderboard.md` from "
             + ", ".join(f"`{s}`" for s in sources) + ". Per task, reward members and corruption, every learner's "
             "mean over its seeds (each seed its own dataset) with the 95% bootstrap interval over seeds; sorted by "
             "Spearman. The intervals are not paired: for a paired comparison with a test, run "
             "`reward-bench` (docs/reward-bench.md).", ""]
    group = None
    for r in table:
        g = (r["task"], r["members"], r["teacher"])
        if g != group:
            group = g
            heads = [f"{declared(m).short} ({'higher' if declared(m).higher_is_better else 'lower'} is better)"
                     for m in METRICS]
            lines += ["", f"## {r['task']}, {r['members']} members, {r['teacher']}", "",
                      "| learner | seeds | " + " | ".join(heads) + " |", "|---|---:|" + "---:|" * len(METRICS)]
        cells = " | ".join(f"{mean:.3f} [{lo:.3f}, {hi:.3f}]" for mean, lo, hi in (r[m] for m in METRICS))
        lines.append(f"| {r['learner']} | {r['seeds']} | {cells} |")
    return "\n".join(lines) + "\n"


def reproduction(reports: Sequence[Path]) -> list[str]:
    """The section on what the suites cost and whether they reproduce the committed cells."""
    import json

    lines = ["", "## What a suite costs, and the baselines reproduced", "",
             "From the committed reward-bench reports (" + ", ".join(f"`{p.relative_to(ROOT)}`" for p in reports)
             + "): a committed learner run again through `reward-bench`, its cells against its committed ones.", "",
             "| suite | learner | cells | CPU | wall time | command | reproduction |", "|---|---|---:|---|---:|---|---|"]
    for path in reports:
        r = json.loads(path.read_text())
        rep = r["reproduction"] or {}
        verdict = (f"{rep['verdict']}; largest difference {rep['max_abs_difference']:.3g} over {rep['cells']} cells "
                   f"(committed cells' CPU: {', '.join(rep['committed_cpu'])})" if rep else "-")
        lines.append(f"| {r['suite']} | {r['learner']} | {r['cells']} | {r['cpu']} | {r['wall_s']:.0f} s | "
                     f"`{r['command']}` | {verdict} |")
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.reports.leaderboard", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("--add", nargs="*", default=[], help="further results logs (a reward-bench run's)")
    args = p.parse_args(argv)
    sources = [*LOGS, *args.add]
    paths = [ROOT / s if not Path(s).is_absolute() and (ROOT / s).exists() else Path(s) for s in sources]
    from prefdata.common.atomic import replace_text

    text = markdown(rows(paths), sources)
    reports = [ROOT / r for r in REPORTS if (ROOT / r).is_file()]
    if reports:
        text += "\n".join(reproduction(reports)) + "\n"
    replace_text(args.out, text, "leaderboard")
    return 0


if __name__ == "__main__":
    sys.exit(main())
