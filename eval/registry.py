"""Every metric of a learned reward declared once: its name (the key in an evaluation's result and
in a results log), what it measures, which direction is better, and which part of the evaluation
computes it. Single evaluations, ``reward-eval compare``, the sweep tables, the robustness cell's
best checkpoint and every report read these declarations; nothing else says "lower is better".
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Metric:
    name: str
    title: str
    """What it measures, as a report's section heading says it."""
    short: str
    """A column or axis label."""
    higher_is_better: bool
    source: str
    """What computes it: ``episodes`` (held-out returns, ``eval.metrics``), ``pairs`` (fresh held-out
    pairs and the oracle, ``eval.evaluation``), ``labels`` (the same pairs and the teacher's own labels),
    ``epic`` (``eval.epic``), ``policy`` (``eval.policy``: the policy the reward trains)."""

    @property
    def lower_is_better(self) -> bool:
        return not self.higher_is_better

    def better(self, a: float, b: float) -> bool:
        """Is ``a`` better than ``b``?"""
        return a > b if self.higher_is_better else a < b


_DECLARED = (
    Metric("spearman_episode", "Spearman of held-out episode returns", "Spearman (episodes)", True, "episodes"),
    Metric("pearson_episode", "Pearson of held-out episode returns", "Pearson (episodes)", True, "episodes"),
    Metric("spearman_step", "Spearman of held-out per-step rewards", "Spearman (steps)", True, "episodes"),
    Metric("epic", "EPIC distance to the true reward", "EPIC", False, "epic"),
    Metric("accuracy_oracle", "pair accuracy against the oracle (fresh held-out pairs)", "accuracy vs oracle", True,
           "pairs"),
    Metric("accuracy_oracle_gap", "the true reward's accuracy against the oracle minus the model's", "accuracy gap (oracle)",
           False, "pairs"),
    Metric("ece", "ECE against the oracle", "ECE", False, "pairs"),
    Metric("nll", "NLL against the oracle", "NLL", False, "pairs"),
    Metric("brier", "Brier score against the oracle", "Brier", False, "pairs"),
    Metric("accuracy_labels", "pair accuracy against the teacher's own labels", "accuracy vs labels", True, "labels"),
    Metric("accuracy_labels_true_reward", "the true reward's accuracy against the teacher's labels",
           "true reward's accuracy vs labels", True, "labels"),
    Metric("accuracy_labels_gap", "the true reward's accuracy against the labels minus the model's", "accuracy gap (labels)",
           False, "labels"),
    Metric("ece_labels", "ECE against the teacher's own labels", "ECE (labels)", False, "labels"),
    Metric("nll_labels", "NLL against the teacher's own labels", "NLL (labels)", False, "labels"),
    Metric("brier_labels", "Brier score against the teacher's own labels", "Brier (labels)", False, "labels"),
    Metric("policy_score", "normalised score of the IQL policy trained on the reward", "policy score", True, "policy"),
    Metric("policy_score_last3", "normalised score of the IQL policy, averaged over its last three evaluations",
           "policy score (last 3)", True, "policy"),
    Metric("policy_return", "mean return of the IQL policy trained on the reward", "policy return", True, "policy"),
)

METRICS: dict[str, Metric] = {m.name: m for m in _DECLARED}
"""Every declared metric by name, in the order reports list them."""


def metric(name: str) -> Metric:
    """The declaration of ``name``; a derived key (``best_ece``, ``early_nll``, ``ece_q1``) is declared
    by the metric it derives from."""
    if name in METRICS:
        return METRICS[name]
    for prefix in ("best_", "early_", "middle_"):
        if name.startswith(prefix) and name[len(prefix):] in METRICS:
            return METRICS[name[len(prefix):]]
    raise KeyError(f"no metric {name!r} is declared; declared: {', '.join(METRICS)}")


def lower_is_better(name: str) -> bool:
    """True for a metric where lower is better (ECE, NLL, Brier, EPIC, the accuracy gaps); False for
    an undeclared key, which no consumer ranks."""
    try:
        return metric(name).lower_is_better
    except KeyError:
        return False


EVALUATED = tuple(m.name for m in _DECLARED if m.source in ("episodes", "pairs", "labels", "epic"))
"""What ``eval.evaluate`` returns."""
SUMMARY = ("spearman_episode", "pearson_episode", "spearman_step", "epic", "accuracy_oracle", "accuracy_labels",
           "accuracy_labels_true_reward", "ece", "nll", "brier", "ece_labels", "nll_labels", "brier_labels")
"""What ``reward-eval RUN`` prints, in this order."""
COMPARED = ("spearman_episode", "pearson_episode", "spearman_step", "epic", "accuracy_oracle", "accuracy_labels",
            "ece", "nll", "brier")
"""What ``reward-eval compare`` and a sweep's table aggregate over seeds by default."""
ACROSS_TASKS = ("spearman_episode", "accuracy_oracle", "ece", "epic")
"""What ``compare`` aggregates across tasks (IQM, probability of improvement) by default."""
HEADLINE = ("spearman_episode", "accuracy_oracle", "ece")
"""The three a comparison plots and a sweep's table shows first: ranking, accuracy, calibration."""
