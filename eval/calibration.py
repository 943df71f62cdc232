"""Calibration of P(sigma^1 > sigma^0): reliability bins, ECE, negative log-likelihood, Brier score.

Reliability follows Guo et al. (2017), as the paper's Figure 16: each pair's confidence is the
probability of the segment the model prefers, max(p, 1 - p) in [0.5, 1]; a pair is correct when that
segment is the labelled one. Confidences are cut into equal-width bins over [0.5, 1] (a binary
model is never less than 50% confident). ECE = sum over bins of (bin share) * |accuracy - confidence|.
scikit-learn has no ECE; NLL and Brier come from ``sklearn.metrics``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from sklearn.metrics import brier_score_loss, log_loss

from eval.config import DEFAULT_BINS
from prefdata.common.errors import PrefDataError


@dataclass(frozen=True)
class Reliability:
    """Per-bin calibration. edges: (B + 1,) confidence bin edges over [0.5, 1]; confidence,
    accuracy: (B,) mean confidence and share correct per bin (NaN in empty bins); count: (B,) int."""

    edges: np.ndarray
    confidence: np.ndarray
    accuracy: np.ndarray
    count: np.ndarray

    @property
    def n_bins(self) -> int:
        return len(self.count)

    @property
    def ece(self) -> float:
        filled = self.count > 0
        if not filled.any():
            return math.nan
        weight = self.count[filled] / self.count.sum()
        return float(np.sum(weight * np.abs(self.accuracy[filled] - self.confidence[filled])))

    @property
    def overconfidence(self) -> float:
        """Mean confidence minus accuracy over all pairs: > 0 overconfident, < 0 underconfident
        (ECE without the absolute value, so gaps of opposite sign cancel)."""
        return signed_gap(self.confidence, self.accuracy, self.count)


def signed_gap(confidence: np.ndarray, accuracy: np.ndarray, count: np.ndarray) -> float:
    """Count-weighted mean of (confidence - accuracy) over bins. All (B,), NaN in empty bins."""
    count = np.asarray(count, dtype=np.float64)
    filled = count > 0
    if not filled.any():
        return math.nan
    gap = np.asarray(confidence, dtype=np.float64)[filled] - np.asarray(accuracy, dtype=np.float64)[filled]
    return float(np.sum(count[filled] * gap) / count.sum())


def _decided(p_second: np.ndarray, label: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop pairs labelled equal; return (p, second) as (K,) float64 and (K,) bool."""
    p = np.asarray(p_second, dtype=np.float64).ravel()
    label = np.asarray(label, dtype=np.float64).reshape(-1, 2)
    if len(p) != len(label):
        raise PrefDataError(f"calibration: {len(p)} predictions for {len(label)} labels")
    if np.any((p < 0) | (p > 1)) or not np.all(np.isfinite(p)):
        raise PrefDataError("calibration: predicted probabilities must be finite and lie in [0, 1]")
    decided = label[:, 1] != 0.5
    return p[decided], label[decided, 1] > 0.5


def reliability(p_second: np.ndarray, label: np.ndarray, n_bins: int = DEFAULT_BINS) -> Reliability:
    """Reliability bins of a preference model. p_second: (N,); label: (N, 2) (equal pairs left out)."""
    if n_bins < 1:
        raise PrefDataError(f"calibration: need at least one bin, got {n_bins}")
    p, second = _decided(p_second, label)
    confidence = np.maximum(p, 1.0 - p)
    correct = (p > 0.5) == second
    edges = np.linspace(0.5, 1.0, n_bins + 1)
    # Bins are closed on the right, (a, b], and the first also takes 0.5 itself.
    which = np.clip(np.searchsorted(edges, confidence, side="left") - 1, 0, n_bins - 1)
    count = np.bincount(which, minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        conf_mean = np.bincount(which, weights=confidence, minlength=n_bins) / count
        acc_mean = np.bincount(which, weights=correct.astype(np.float64), minlength=n_bins) / count
    return Reliability(edges=edges, confidence=conf_mean, accuracy=acc_mean, count=count)


def probabilistic_scores(p_second: np.ndarray, label: np.ndarray) -> dict[str, float]:
    """Mean negative log-likelihood and Brier score of P(second) against hard labels (equal pairs
    left out). Probabilities of exactly 0 or 1 are clipped by scikit-learn, so NLL stays finite."""
    p, second = _decided(p_second, label)
    if len(p) == 0:
        return {"nll": math.nan, "brier": math.nan}
    return {"nll": float(log_loss(second, p, labels=[False, True])),
            "brier": float(brier_score_loss(second, p, pos_label=True))}
