"""How well a learned reward ranks behaviour: return correlations and pair accuracy.

All statistics come from scipy / scikit-learn; this module only decides what is compared with what
and counts what was left out (ties, equal labels).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats
from sklearn.metrics import accuracy_score

from prefdata.common.errors import PrefDataError


def _correlation(fn, x: np.ndarray, y: np.ndarray) -> float:
    """A correlation that is NaN, not an exception or a warning, when either side is constant."""
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise PrefDataError(f"correlation: arrays differ in length ({x.size} and {y.size})")
    if x.size < 2 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return math.nan
    return float(fn(x, y).statistic)


def return_correlations(true_return: np.ndarray, pred_return: np.ndarray) -> dict[str, float]:
    """Spearman and Pearson correlation of episode returns. Both (E,) -> floats (NaN if constant)."""
    return {"spearman_episode": _correlation(stats.spearmanr, true_return, pred_return),
            "pearson_episode": _correlation(stats.pearsonr, true_return, pred_return)}


def step_spearman(true_reward: np.ndarray, pred_reward: np.ndarray) -> float:
    """Spearman correlation of per-step rewards over all steps. Both (S,) -> float."""
    return _correlation(stats.spearmanr, true_reward, pred_reward)


def pair_accuracy(p_second: np.ndarray, label: np.ndarray) -> tuple[float, int]:
    """Share of pairs whose preferred segment the model picks.

    p_second: (N,) predicted P(second preferred); label: (N, 2) distributions, column 1 = P(second).
    Pairs labelled equal (0.5, 0.5) have no preferred segment and are left out; a prediction of
    exactly 0.5 counts as choosing the first segment, as the teachers break ties. Returns
    (accuracy, number of pairs counted); accuracy is NaN when no pair is left.
    """
    p_second = np.asarray(p_second, dtype=np.float64).ravel()
    label = np.asarray(label, dtype=np.float64).reshape(-1, 2)
    if len(p_second) != len(label):
        raise PrefDataError(f"pair accuracy: {len(p_second)} predictions for {len(label)} labels")
    decided = label[:, 1] != 0.5
    if not decided.any():
        return math.nan, 0
    truth = label[decided, 1] > 0.5
    return float(accuracy_score(truth, p_second[decided] > 0.5)), int(decided.sum())
