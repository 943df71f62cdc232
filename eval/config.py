"""The settings of an evaluation and of a comparison, apart from the code that runs them: ``reward-eval``
reads them into its options without importing PyTorch or SciPy, so that bad input is refused in well
under a second."""

from __future__ import annotations

from dataclasses import dataclass

from eval.registry import ACROSS_TASKS, COMPARED, with_plugins
from prefdata.common.errors import PrefDataError

DEFAULT_BINS = 10
"""Equal-width confidence bins over [0.5, 1] for ECE and the reliability diagram."""


@dataclass(frozen=True)
class EvalConfig:
    """Settings of one evaluation (recorded in its output)."""

    n_pairs: int = 2000
    """Fresh pairs cut from the held-out episodes for accuracy and calibration."""
    pair_seed: int = 0
    """Seed of the pairs' segments and of the teacher's draws on them; the same for every run, so
    runs on one dataset are judged on identical pairs."""
    ece_bins: int = DEFAULT_BINS
    """Equal-width confidence bins over [0.5, 1] for ECE and the reliability diagram."""

    def __post_init__(self) -> None:
        if self.n_pairs < 1:
            raise PrefDataError(f"evaluation: n_pairs must be >= 1, got {self.n_pairs}")
        if self.ece_bins < 1:
            raise PrefDataError(f"evaluation: ece_bins must be >= 1, got {self.ece_bins}")
        if self.pair_seed < 0:
            raise PrefDataError(f"evaluation: pair_seed must be >= 0, got {self.pair_seed}")


METRICS = COMPARED
"""The metrics aggregated by default (keys of an evaluation result, declared in ``eval.registry``)."""


@dataclass(frozen=True)
class CompareConfig:
    """How runs are aggregated."""

    metrics: tuple[str, ...] = METRICS
    """Evaluation keys to aggregate."""
    baseline: str = "none"
    """Method the others are paired against; it must be among the runs' methods (none: the PEBBLE runs, where there are any)."""
    n_resamples: int = 10000
    """Bootstrap resamples per interval."""
    bootstrap_seed: int = 0
    """Seed of the bootstrap's generator."""
    confidence: float = 0.95
    """Confidence level of the intervals."""
    aggregate_metrics: tuple[str, ...] = ACROSS_TASKS
    """Metrics aggregated over tasks (IQM, probability of improvement)."""
    aggregate_resamples: int = 2000
    """Stratified bootstrap resamples of the across-task aggregates (each resample is a Python loop)."""

    def __post_init__(self) -> None:
        if tuple(self.metrics) == METRICS:  # the default selection compares every plug-in metric too
            object.__setattr__(self, "metrics", with_plugins(METRICS))
        if not 0 < self.confidence < 1:
            raise PrefDataError(f"compare: confidence must lie in (0, 1), got {self.confidence}")
        if self.n_resamples < 100:
            raise PrefDataError(f"compare: use at least 100 bootstrap resamples, got {self.n_resamples}")
