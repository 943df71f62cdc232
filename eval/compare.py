"""Runs compared over seeds: group evaluation results by method and dataset, aggregate each metric.

Per group and metric: mean, sample standard deviation, interquartile mean (scipy's ``trim_mean``
with 25% cut at each end, as rliable computes it) and a 95% confidence interval of the mean and of
the IQM from ``scipy.stats.bootstrap`` (percentile method, 10 000 resamples, a generator seeded
with ``CompareConfig.bootstrap_seed``, so the intervals are reproducible). Paired differences:
each method minus the baseline on the same dataset file and training seed, aggregated the same way.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from scipy import stats

from prefdata.common.errors import PrefDataError

METRICS = ("spearman_episode", "pearson_episode", "spearman_step", "epic", "accuracy_oracle", "accuracy_labels",
           "ece", "nll", "brier")
"""The metrics aggregated by default (keys of an evaluation result)."""


@dataclass(frozen=True)
class CompareConfig:
    """How runs are aggregated."""

    metrics: tuple[str, ...] = METRICS
    """Evaluation keys to aggregate."""
    baseline: str = "none"
    """Method the others are paired against (``none`` is PEBBLE, no mixup)."""
    n_resamples: int = 10000
    """Bootstrap resamples per interval."""
    bootstrap_seed: int = 0
    """Seed of the bootstrap's generator."""
    confidence: float = 0.95
    """Confidence level of the intervals."""

    def __post_init__(self) -> None:
        if not 0 < self.confidence < 1:
            raise PrefDataError(f"compare: confidence must lie in (0, 1), got {self.confidence}")
        if self.n_resamples < 100:
            raise PrefDataError(f"compare: use at least 100 bootstrap resamples, got {self.n_resamples}")


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50% (25% trimmed from each end)."""
    return stats.trim_mean(x, 0.25, axis=axis)


def _interval(x: np.ndarray, statistic, config: CompareConfig, rng: np.random.Generator) -> tuple[float, float]:
    if len(x) < 2:
        return math.nan, math.nan
    if np.ptp(x) == 0:
        return float(x[0]), float(x[0])
    res = stats.bootstrap((x,), statistic, n_resamples=config.n_resamples, confidence_level=config.confidence,
                          method="percentile", vectorized=True, axis=-1, rng=rng)
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def summarize(values: Sequence[float], config: CompareConfig = CompareConfig()) -> dict[str, Any]:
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
    ci = _interval(x, np.mean, config, rng)
    iqm_ci = _interval(x, iqm, config, rng)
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
    for r in results:
        missing = [k for k in ("method", "env", "teacher") if k not in r]
        if missing:
            raise PrefDataError(f"compare: result of {r.get('run', '?')} lacks {', '.join(missing)}")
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
        paired.append({"dataset": data, "method": method, "baseline": config.baseline, "n_pairs": len(matched),
                       "metrics": {m: summarize([_diff(a.get(m), b.get(m)) for a, b in matched], config)
                                   for m in config.metrics}})
    return {"n_runs": len(results), "metrics": list(config.metrics), "baseline": config.baseline,
            "aggregation": {"iqm": "scipy.stats.trim_mean(x, 0.25)",
                            "ci": f"scipy.stats.bootstrap, percentile, {config.n_resamples} resamples, "
                                  f"level {config.confidence}, seed {config.bootstrap_seed}",
                            "std": "sample standard deviation (ddof=1)"},
            "groups": groups, "paired": paired}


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
    return "\n".join(lines)


def _cell(s: dict[str, Any]) -> str:
    if not s["n"]:
        return "-"
    std = "" if math.isnan(s["std"]) else f"±{s['std']:.3f}"
    ci = "" if math.isnan(s["ci_low"]) else f" [{s['ci_low']:.3f},{s['ci_high']:.3f}]"
    return f"{s['mean']:.3f}{std}{ci}"
