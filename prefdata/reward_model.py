"""The one interface of a learned reward that every stage uses (query selection, evaluation, online
updates), and how ``prefdata`` obtains one without importing the packages above it.

``prefdata`` is the lowest layer: it never imports ``reward_learning``. A package that can open a
reward-model run registers a loader ``load(run_dir) -> RewardModelProtocol`` in the entry-point group
``prefdata.reward_models`` (``reward_learning`` registers ``reward_learning:load`` in pyproject.toml);
``load_reward_model`` looks the loaders up with ``importlib.metadata``.
"""

from __future__ import annotations

import os
from importlib.metadata import entry_points
from typing import Protocol, runtime_checkable

import numpy as np

from prefdata.common.errors import PrefDataError

ENTRY_POINT_GROUP = "prefdata.reward_models"


@runtime_checkable
class RewardModelProtocol(Protocol):
    """A reward-model ensemble seen from outside: numpy in, numpy out (``reward_learning.load`` returns one)."""

    obs_dim: int
    act_dim: int

    def predict(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """(..., obs_dim), (..., act_dim) -> (...) per-step reward (ensemble mean)."""
        ...

    def predict_members(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """(..., obs_dim), (..., act_dim) -> (M, ...) every member's per-step reward."""
        ...

    def preference_prob(self, obs0: np.ndarray, act0: np.ndarray, obs1: np.ndarray, act1: np.ndarray) -> np.ndarray:
        """(N, H, dim) each -> (N,) ensemble-mean P(second segment preferred)."""
        ...

    def preference_prob_members(self, obs0: np.ndarray, act0: np.ndarray, obs1: np.ndarray,
                                act1: np.ndarray) -> np.ndarray:
        """(N, H, dim) each -> (M, N) each member's P(second segment preferred)."""
        ...


def load_reward_model(run_dir: str | os.PathLike) -> RewardModelProtocol:
    """The model of a reward-model run folder, opened by the first registered loader (by name) that
    accepts it; a PrefDataError naming the folder when none is registered or none accepts it."""
    loaders = sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda ep: ep.name)
    if not loaders:
        raise PrefDataError(f"no reward-model loader is installed (entry-point group {ENTRY_POINT_GROUP!r}); "
                            "install the reward_learning package (pip install -e .)")
    refusals = []
    for ep in loaders:
        try:
            return ep.load()(run_dir)
        except PrefDataError as e:
            refusals.append(str(e))
        except Exception as e:  # a foreign package's own errors, reported with the path
            refusals.append(f"{type(e).__name__}: {e}")
    raise PrefDataError(f"reward-model run {str(run_dir)!r}: {'; '.join(refusals)}")
