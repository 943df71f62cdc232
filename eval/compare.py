"""Runs compared over seeds: group evaluation results by method and dataset, aggregate each metric.

Per group and metric: mean, sample standard deviation, interquartile mean (scipy's ``trim_mean``
with 25% cut at each end, as rliable computes it) and a 95% confidence interval of the mean and of
the IQM from ``eval.stats.bootstrap_ci`` (percentile method, 10 000 resamples, a generator seeded
with ``CompareConfig.bootstrap_seed``, so the intervals are reproducible; the draw and interval of
``scipy.stats.bootstrap``). Paired differences:
each method minus the baseline on the same dataset file and training seed, aggregated the same way,
with the Wilcoxon signed-rank p of the differences (``wilcoxon_p``). Across tasks (dataset groups),
for each method run on every task the baseline was: IQM, probability of improvement over the
baseline and their stratified bootstrap CIs (``eval.stats``, rliable's definitions) for each of
``CompareConfig.aggregate_metrics``.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import numpy as np

from eval.config import METRICS as METRICS  # re-exported: where the default selection was first defined
from eval.config import CompareConfig
from eval.registry import lower_is_better
from eval.stats import bootstrap_ci, iqm, iqm_over_tasks, probability_of_improvement, stratified_bootstrap_ci, wilcoxon_p
from prefdata.common.errors import PrefDataError
from prefdata.common.readers import Num, Opt, check


def summarize(values: Sequence[float | None], config: CompareConfig = CompareConfig()) -> dict[str, Any]:
    """Aggregate one metric over seeds. values: (n,) (NaN and None are dropped and counted). Each
    call bootstraps with a fresh generator seeded by ``config.bootstrap_seed``, so a group's
    interval does not depend on which other groups are compared."""
    raw = np.array([math.nan if v is None else float(v) for v in values], dtype=np.float64)
    x = raw[np.isfinite(raw)]
    rng = np.random.default_rng(config.bootstrap_seed)
    out: dict[str, Any] = {"n": int(len(x)), "n_missing": int(len(raw) - len(x))}
    if len(x) == 0:
        return {**out, "mean": math.nan, "std": math.nan, "iqm": math.nan, "ci_low": math.nan,
                "ci_high": math.nan, "iqm_ci_low": math.nan, "iqm_ci_high": math.nan, "values": []}
    ci = bootstrap_ci(x, rng, np.mean, config.n_resamples, config.confidence)
    iqm_ci = bootstrap_ci(x, rng, iqm, config.n_resamples, config.confidence)
    return {**out, "mean": float(x.mean()), "std": float(x.std(ddof=1)) if len(x) > 1 else math.nan,
            "iqm": float(iqm(x)), "ci_low": ci[0], "ci_high": ci[1], "iqm_ci_low": iqm_ci[0],
            "iqm_ci_high": iqm_ci[1], "values": x.tolist()}


def dataset_label(result: dict[str, Any]) -> str:
    """The dataset group of a result: env and teacher, not the dataset's seed."""
    return f"{result.get('env')}/{result.get('teacher')}"


def _pair_key(result: dict[str, Any]) -> tuple:
    return (result.get("dataset_sha256"), result.get("seed"))


def compare_results(results: Sequence[dict[str, Any]], config: CompareConfig = CompareConfig()) -> dict[str, Any]:
    """Aggregate evaluation results (``eval.evaluate`` outputs) by (dataset group, method)."""
    if not results:
        raise PrefDataError("compare: no runs given")
    schema = {"method": str, "env": Opt(str), "teacher": Opt(str), "seed": Opt(Num(int)),
              **{m: Opt(Num(float, finite=False)) for m in config.metrics}}
    for k, r in enumerate(results):
        where = f"compare: result of {r.get('run', k + 1) if isinstance(r, dict) else k + 1}"
        if isinstance(r, dict):
            missing = [key for key in ("method", "env", "teacher") if key not in r]
            if missing:
                raise PrefDataError(f"{where} lacks {', '.join(missing)}")
        check(r, schema, where)
    cells: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in results:
        cells[(dataset_label(r), r["method"])].append(r)
    groups = []
    for (data, method), rs in sorted(cells.items()):
        groups.append({"dataset": data, "method": method, "n_runs": len(rs),
                       "seeds": [r.get("seed") for r in rs],
                       "metrics": {m: summarize([r.get(m) for r in rs], config) for m in config.metrics}})
    paired = []
    for (data, method), rs in sorted(cells.items()):
        base = {_pair_key(r): r for r in cells.get((data, config.baseline), [])}
        if method == config.baseline or not base:
            continue
        matched = [(r, base[_pair_key(r)]) for r in rs if _pair_key(r) in base]
        if not matched:
            continue
        metrics = {}
        for m in config.metrics:
            diffs = [_diff(a.get(m), b.get(m)) for a, b in matched]
            metrics[m] = {**summarize(diffs, config), "wilcoxon_p": wilcoxon_p(np.array(diffs))}
        paired.append({"dataset": data, "method": method, "baseline": config.baseline, "n_pairs": len(matched),
                       "metrics": metrics})
    return {"n_runs": len(results), "metrics": list(config.metrics), "baseline": config.baseline,
            "aggregation": {"iqm": "scipy.stats.trim_mean(x, 0.25)",
                            "ci": f"eval.stats.bootstrap_ci (scipy.stats.bootstrap's percentile interval), {config.n_resamples} resamples, "
                                  f"level {config.confidence}, seed {config.bootstrap_seed}",
                            "std": "sample standard deviation (ddof=1)",
                            "wilcoxon_p": "scipy.stats.wilcoxon of the paired differences, two-sided",
                            "across_tasks": f"eval.stats (rliable's IQM, probability of improvement), stratified "
                                            f"bootstrap, {config.aggregate_resamples} resamples"},
            "groups": groups, "paired": paired, "across_tasks": across_tasks(cells, config)}


def across_tasks(cells: dict[tuple[str, str], list[dict]], config: CompareConfig) -> list[dict[str, Any]]:
    """Per method run on every task the baseline was run on: IQM over tasks and the probability of
    improvement over the baseline, each with a stratified bootstrap CI (rliable's definitions)."""
    tasks = sorted({d for d, m in cells if m == config.baseline})
    out = []
    for method in sorted({m for _, m in cells}):
        if not tasks or any((t, method) not in cells for t in tasks):
            continue
        entry: dict[str, Any] = {"method": method, "tasks": tasks, "metrics": {}}
        for metric in config.aggregate_metrics:
            x, y = (_task_scores(cells, tasks, m, metric) for m in (method, config.baseline))
            if x is None or y is None:
                entry["metrics"][metric] = None
                continue
            rng = np.random.default_rng(config.bootstrap_seed)
            lower = lower_is_better(metric)
            n, level = config.aggregate_resamples, config.confidence
            row = {"iqm": iqm_over_tasks(x), "iqm_ci": stratified_bootstrap_ci(iqm_over_tasks, [x], n, level, rng)}
            if method != config.baseline:
                def poi(a, b, lower=lower):
                    return probability_of_improvement(a, b, lower)

                row["prob_improvement"] = poi(x, y)
                row["prob_improvement_ci"] = stratified_bootstrap_ci(poi, [x, y], n, level, rng)
            entry["metrics"][metric] = row
        out.append(entry)
    return out


def _task_scores(cells, tasks, method, metric) -> list[np.ndarray] | None:
    """(runs,) finite scores per task, or None where a task has none."""
    out = []
    for t in tasks:
        v = np.array([math.nan if r.get(metric) is None else float(r[metric]) for r in cells[(t, method)]])
        v = v[np.isfinite(v)]
        if len(v) == 0:
            return None
        out.append(v)
    return out


def _diff(a: Any, b: Any) -> float:
    if a is None or b is None:
        return math.nan
    return float(a) - float(b)


def format_table(comparison: dict[str, Any], metrics: Sequence[str] | None = None) -> str:
    """A plain-text table: one row per (dataset, method), mean ± std [CI] per metric."""
    metrics = list(metrics or comparison["metrics"])
    lines = []
    header = f"{'dataset':<34} {'method':<10} {'n':>3}  " + "  ".join(f"{m:>28}" for m in metrics)
    lines.append(header)
    for g in comparison["groups"]:
        cells = [_cell(g["metrics"][m]) for m in metrics]
        lines.append(f"{g['dataset']:<34} {g['method']:<10} {g['n_runs']:>3}  " + "  ".join(f"{c:>28}" for c in cells))
    if comparison["paired"]:
        lines.append("")
        lines.append(f"paired differences (method - {comparison['baseline']}, same dataset and seed):")
        for g in comparison["paired"]:
            cells = [_cell(g["metrics"][m]) for m in metrics]
            lines.append(f"{g['dataset']:<34} {g['method']:<10} {g['n_pairs']:>3}  " + "  ".join(f"{c:>28}" for c in cells))
    if comparison.get("across_tasks"):
        lines.append("")
        lines.append(f"across tasks (IQM [stratified bootstrap CI]; P(better than {comparison['baseline']})):")
        for entry in comparison["across_tasks"]:
            cells = []
            for m in metrics:
                row = entry["metrics"].get(m)
                if row is None:
                    cells.append("-")
                    continue
                poi = f" P={row['prob_improvement']:.2f}" if "prob_improvement" in row else ""
                cells.append(f"{row['iqm']:.3f} [{row['iqm_ci'][0]:.3f},{row['iqm_ci'][1]:.3f}]{poi}")
            lines.append(f"{'(all)':<34} {entry['method']:<10} {len(entry['tasks']):>3}  "
                         + "  ".join(f"{c:>28}" for c in cells))
    return "\n".join(lines)


def _cell(s: dict[str, Any]) -> str:
    if not s["n"]:
        return "-"
    std = "" if math.isnan(s["std"]) else f"±{s['std']:.3f}"
    ci = "" if math.isnan(s["ci_low"]) else f" [{s['ci_low']:.3f},{s['ci_high']:.3f}]"
    return f"{s['mean']:.3f}{std}{ci}"
