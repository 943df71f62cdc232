"""Every interval and test the toolkit reports, in one module (rliable's shape): ``reward-eval
compare``, a sweep's table and every report of ``bench.reports`` call these, never a copy.

- ``bootstrap_ci``: the percentile bootstrap of one statistic (mean, IQM, ...) of one sample, all
  resamples drawn at once (``rng.integers(n, size=(resamples, n))``, the draw ``scipy.stats.bootstrap``
  makes, so it gives scipy's interval for the same generator, tested).
- ``stratified_bootstrap_ci``: rliable's stratified bootstrap over tasks (Agarwal et al., NeurIPS
  2021): every resample draws each task's runs with replacement within the task, recomputes the
  statistic; the percentile interval of the resamples.
- ``iqm_over_tasks`` (the mean of the middle 50% of all runs pooled) and ``probability_of_improvement``
  (per task the Mann-Whitney share of run pairs with x better than y, ties one half; averaged over tasks).
- Paired tests: ``wilcoxon_p`` (two-sided signed-rank), ``paired_stats`` (mean, bootstrap CI and p of
  paired differences) and ``holm`` (Holm-Bonferroni over a table's comparisons).
- ``stream``: the random stream of one comparison, seeded by what it compares, so a comparison's
  interval does not depend on what else a report holds.

Written here rather than taken from ``rliable``: that package pulls in ``arch`` and its statistics
stack, more than these formulas need. Which direction is better for a metric is declared once, in
``eval.registry``.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Sequence

import numpy as np
from scipy import stats

Scores = Sequence[np.ndarray]
"""One (runs,) array per task."""

RESAMPLES = 10000
"""Resamples of a one-sample bootstrap (vectorised: cheap)."""


def stream(*key: object) -> np.random.Generator:
    """The bootstrap's random stream for one comparison, seeded by what it compares (metric, cell,
    learner...): a comparison's CI does not depend on which other logs, cells or learners a report
    holds, so adding a log moves no interval it already printed."""
    digest = hashlib.sha256("\x1f".join(map(str, key)).encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean of one sample: the mean of the middle 50% (25% trimmed from each end)."""
    return stats.trim_mean(x, 0.25, axis=axis)


def bootstrap_ci(x: np.ndarray, rng: np.random.Generator, statistic: Callable[..., np.ndarray] = np.mean,
                 n_resamples: int = RESAMPLES, confidence: float = 0.95) -> tuple[float, float]:
    """Percentile interval of ``statistic(resample, axis=-1)`` over ``n_resamples`` resamples of the
    (n,) sample ``x``; NaN bounds under two values, the value itself for a constant sample."""
    x = np.asarray(x, dtype=np.float64)
    if len(x) < 2:
        return math.nan, math.nan
    if np.ptp(x) == 0:
        return float(x[0]), float(x[0])
    values = statistic(x[rng.integers(len(x), size=(n_resamples, len(x)))], axis=-1)
    tail = (1 - confidence) / 2
    low, high = np.percentile(values, [tail * 100, (1 - tail) * 100])
    return float(low), float(high)


def iqm_over_tasks(scores: Scores) -> float:
    """scipy's ``trim_mean(x, 0.25)`` of the pooled runs written out for finite floats (the same
    partition and mean, so the same bits): the stratified bootstrap calls it thousands of times and
    scipy's argument handling cost 2 ms a call, 90% of the robustness report's time."""
    x = np.concatenate(scores)
    if x.size == 0 or x.dtype.kind != "f" or not np.isfinite(x).all():
        return float(stats.trim_mean(x, 0.25))
    low = int(0.25 * x.size)
    high = x.size - low
    return float(np.mean(np.partition(x, (low, high - 1))[low:high]))


def probability_of_improvement(x: Scores, y: Scores, lower_is_better: bool = False) -> float:
    """P(X > Y) averaged over tasks; x[t], y[t]: the runs of X and of Y on task t."""
    per_task = []
    for a, b in zip(x, y):
        diff = a[:, None] - b[None, :]
        if lower_is_better:
            diff = -diff
        per_task.append(float(np.mean((diff > 0) + 0.5 * (diff == 0))))
    return float(np.mean(per_task))


def stratified_bootstrap_ci(statistic: Callable[..., float], groups: Sequence[Scores], n_resamples: int,
                            confidence: float, rng: np.random.Generator) -> tuple[float, float]:
    """Percentile interval of ``statistic(*groups)`` over stratified resamples: each of ``groups`` (a
    method's per-task runs) is resampled within every task independently."""
    values = np.empty(n_resamples)
    for k in range(n_resamples):
        values[k] = statistic(*[[t[rng.integers(len(t), size=len(t))] for t in g] for g in groups])
    tail = (1 - confidence) / 2 * 100
    low, high = np.percentile(values, [tail, 100 - tail])
    return float(low), float(high)


def wilcoxon_p(differences: np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p of paired differences; NaN for fewer than two or all zero."""
    d = np.asarray(differences, dtype=np.float64)
    d = d[np.isfinite(d)]
    if len(d) < 2 or not np.any(d != 0):
        return math.nan
    return float(stats.wilcoxon(d).pvalue)


def paired_stats(d: np.ndarray, rng: np.random.Generator) -> tuple[float, float, float, float]:
    """Mean, 95% bootstrap CI and Wilcoxon p of paired differences (NaN where there are none)."""
    lo, hi = bootstrap_ci(d, rng)
    return float(d.mean()) if len(d) else math.nan, lo, hi, wilcoxon_p(d)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values (NaN stays NaN and is not counted as a comparison)."""
    p = np.asarray(pvalues, dtype=float)
    ok = np.flatnonzero(np.isfinite(p))
    adjusted = np.full(len(p), math.nan)
    order = ok[np.argsort(p[ok])]
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(order) - rank) * p[i]))
        adjusted[i] = running
    return adjusted.tolist()
