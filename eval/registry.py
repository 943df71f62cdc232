"""Every metric of a learned reward declared once: its name (the key in an evaluation's result and
in a results log), what it measures, which direction is better, and which part of the evaluation
computes it. Single evaluations, ``reward-eval compare``, the sweep tables, the robustness cell's
best checkpoint and every report read these declarations; nothing else says "lower is better".

Metrics are plug-ins (``prefdata.common.plugins``): the entry-point group ``eval.metrics`` names a
``Metric`` or a tuple of them; this project's built-ins are its entry point ``builtin``
(``BUILTIN``). An outside package adds a metric with one declaration and one entry point: a
``Metric`` with a ``compute(inputs: MetricInputs) -> float`` and the data it needs as its
``source`` (``episodes``, ``pairs`` or ``labels``). ``reward-eval`` then computes and prints it,
``compare`` compares it, a robustness cell records it at every checkpoint, and the reports title it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

import numpy as np

from prefdata.common.errors import PrefDataError


@dataclass(frozen=True)
class MetricInputs:
    """What a metric plug-in may read of one evaluation: the held-out episodes' returns and steps, the
    model's probabilities on the fresh held-out pairs with the oracle's labels, and where the dataset
    has them, the same for its own pairs and the teacher's labels."""

    true_return: np.ndarray
    """(E,) true returns of the held-out episodes."""
    pred_return: np.ndarray
    """(E,) the model's returns of the same episodes."""
    true_step: np.ndarray
    """(S,) true per-step rewards of the held-out episodes."""
    pred_step: np.ndarray
    """(S,) the model's per-step rewards."""
    pair_prob: np.ndarray
    """(P,) the model's probability that the second segment is better, on the fresh held-out pairs."""
    oracle_label: np.ndarray
    """(P, 2) the oracle's label distributions of those pairs (0.5, 0.5 on ties)."""
    label_prob: np.ndarray | None
    """(K,) the model's probabilities on the teacher-labelled pairs kept, or None."""
    label: np.ndarray | None
    """(K, 2) the teacher's labels of those pairs, or None."""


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
    ``epic`` (``eval.epic``), ``policy`` (``eval.policy``: the policy the reward trains). For a
    plug-in: the data its ``compute`` needs (``episodes``, ``pairs`` or ``labels``)."""
    compute: Callable[[MetricInputs], float] | None = None
    """A plug-in's function; None for the built-ins, which the evaluation computes itself."""

    @property
    def lower_is_better(self) -> bool:
        return not self.higher_is_better

    def better(self, a: float, b: float) -> bool:
        """Is ``a`` better than ``b``?"""
        return a > b if self.higher_is_better else a < b


BUILTIN: tuple[Metric, ...] = (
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
    Metric("policy_score_final_many", "normalised score of the IQL policy's final evaluation on the [policy] "
           "table's final_episodes episodes (recorded only where it is set)", "policy score (final, many episodes)",
           True, "policy"),
)

PLUGIN_SOURCES = ("episodes", "pairs", "labels")


class _Declared(Mapping[str, Metric]):
    """Every installed metric by name: the built-ins, then the plug-ins, read on first use from the
    ``eval.metrics`` entry points through the registry every plug-in kind shares
    (``prefdata.common.plugins.Registry``); an entry may be one metric or a bundle of them."""

    def __init__(self) -> None:
        self._all: dict[str, Metric] | None = None

    def _load(self) -> dict[str, Metric]:
        if self._all is None:
            from prefdata.common.plugins import Registry

            found: dict[str, Metric] = {}
            registry: Registry[Metric | tuple[Metric, ...]] = Registry("eval.metrics", "builtin")
            for entry, obj in registry.load_all().items():
                for m in (obj if isinstance(obj, (tuple, list)) else (obj,)):
                    _check(entry, m, found)
                    found[m.name] = m
            builtin = {m.name: m for m in BUILTIN}
            self._all = {**builtin, **{k: m for k, m in found.items() if k not in builtin}}
        return self._all

    def __getitem__(self, name: str) -> Metric:
        return self._load()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._load())

    def __len__(self) -> int:
        return len(self._load())


def _check(entry: str, m: object, found: dict[str, Metric]) -> None:
    if not isinstance(m, Metric):
        raise PrefDataError(f"metric plug-in {entry!r} gives {m!r}, not an eval.registry.Metric")
    if m.name in found and found[m.name] is not m:
        raise PrefDataError(f"metric plug-in {entry!r}: a metric named {m.name!r} is already declared")
    if m not in BUILTIN and (m.compute is None or m.source not in PLUGIN_SOURCES):
        raise PrefDataError(f"metric plug-in {entry!r}: {m.name} needs a compute function and a source among "
                            f"{', '.join(PLUGIN_SOURCES)}")


METRICS: Mapping[str, Metric] = _Declared()
"""Every declared metric by name, in the order reports list them (built-ins, then plug-ins)."""


def plugins() -> list[Metric]:
    """The installed metrics that are not built in (each with its ``compute``)."""
    return [m for m in METRICS.values() if m.compute is not None]


def with_plugins(names: tuple[str, ...]) -> tuple[str, ...]:
    """A default selection of metrics with every plug-in metric added at its end."""
    return (*names, *(m.name for m in plugins() if m.name not in names))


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


EVALUATED = tuple(m.name for m in BUILTIN if m.source in ("episodes", "pairs", "labels", "epic"))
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
