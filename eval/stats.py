"""Aggregates over tasks with rliable's definitions (Agarwal et al., NeurIPS 2021), written here:
the ``rliable`` package pulls in ``arch`` and its statistics stack, more than four formulas need.

- IQM: the mean of the middle 50% of all (task, run) scores pooled, 25% trimmed from each end.
- Probability of improvement P(X > Y): per task, the Mann-Whitney statistic, the share of run pairs
  (x, y) with x better than y, ties counting one half; averaged over the tasks.
- Stratified bootstrap CIs: every resample draws each task's runs with replacement, within the task
  (so every task keeps its number of runs), recomputes the statistic; the interval is the percentile
  interval of the resamples.

Scores are the evaluation metric as it is (no normalisation per task: the project's metrics share a
scale, Spearman and accuracies in [-1, 1] or [0, 1]). For a metric where lower is better (ECE, NLL,
Brier, EPIC) "better" in the probability of improvement means lower.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from scipy import stats

LOWER_IS_BETTER = frozenset({"ece", "nll", "brier", "epic", "ece_labels", "nll_labels", "brier_labels"})

Scores = Sequence[np.ndarray]
"""One (runs,) array per task."""


def iqm_over_tasks(scores: Scores) -> float:
    """scipy's ``trim_mean(x, 0.25)`` written out for finite floats (the same partition and mean, so
    the same bits): the bootstrap calls it thousands of times and scipy's argument handling cost
    2 ms a call, 90% of the robustness report's time."""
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
    d = differences[np.isfinite(differences)]
    if len(d) < 2 or not np.any(d != 0):
        return math.nan
    return float(stats.wilcoxon(d).pvalue)
