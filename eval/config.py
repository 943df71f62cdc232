"""The settings of an evaluation, apart from the code that runs it: ``reward-eval`` reads them into
its options without importing PyTorch, so that bad input is refused in well under a second."""

from __future__ import annotations

from dataclasses import dataclass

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
