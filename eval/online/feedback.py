"""One feedback session of PEBBLE: choose queries from the agent's recent episodes, ask the teacher.

Queries (paper appendix C, "Sampling scheme"): draw N_init = ``init_factor`` x N candidate pairs of
segments uniformly from the recent episodes, score each by the disagreement of the reward ensemble
(std over members of P(second preferred)) and keep the N most uncertain (``prefdata.queries``).
The teacher is a B-Pref teacher whose adaptive thresholds use the agent's current average true
return (paper Eq. 4, eps applied once, see ``prefdata.teachers``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from prefdata.episodes import EpisodeSet
from prefdata.format import PairTable
from prefdata.generate import label_segments
from prefdata.queries import QUERY_METHODS, choose_segments, sample_segments
from prefdata.reward_model import RewardModelProtocol
from prefdata.teachers import Annotator, Thresholds

__all__ = ["QUERY_METHODS", "SessionLabels", "run_session", "select_queries"]


def select_queries(window: EpisodeSet, n_query: int, H: int, rng: np.random.Generator, method: str,
                   model: RewardModelProtocol | None, init_factor: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Segments of ``n_query`` pairs cut from ``window``; pair i is segments (2i, 2i + 1).

    ``method`` 'disagreement' or 'entropy' with a model: the ``n_query`` best-scored of
    ``init_factor * n_query`` uniform candidates (``prefdata.queries``); 'uniform' or no model:
    ``n_query`` uniform pairs. Returns (episode, start): (2 n_query,) int64, episode indexing ``window``.
    """
    if model is None or method == "uniform":
        return sample_segments(window, 2 * n_query, H, rng)
    episode, start, _ = choose_segments(window, n_query, H, rng, method, model, init_factor)
    return episode, start


@dataclass
class SessionLabels:
    """What one session asked and got. seg_episode, seg_start: (2Q,) int64 over the queries asked
    (pair q = segments 2q, 2q + 1; episode indexes the replay buffer's episodes); pairs: the K <= Q
    answered pairs, ``pairs.seg`` indexing those 2Q segments; skipped = Q - K."""

    seg_episode: np.ndarray
    seg_start: np.ndarray
    pairs: PairTable
    thresholds: Thresholds
    step: int

    @property
    def n_queries(self) -> int:
        return len(self.seg_episode) // 2

    @property
    def n_skipped(self) -> int:
        return self.n_queries - len(self.pairs)


def run_session(window: EpisodeSet, window_index: np.ndarray, n_query: int, H: int, episode_length: int,
                annotator: Annotator, mean_return: float, query_rng: np.random.Generator,
                teacher_rng: np.random.Generator, model: RewardModelProtocol | None, step: int,
                method: str = "disagreement", init_factor: int = 10, mean_return_source: str = "",
                obs_keys: Sequence[str] | None = None) -> SessionLabels:
    """Select and label one session's queries. ``window`` holds the recent episodes (true rewards),
    ``window_index`` (E,) their indices among the buffer's episodes; ``mean_return`` (described by
    ``mean_return_source``) sets the teacher's adaptive thresholds."""
    episode, start = select_queries(window, n_query, H, query_rng, method, model, init_factor)
    table, crowd, _ = label_segments(window, episode, start, H, [annotator], episode_length, teacher_rng,
                                     mean_return=mean_return, obs_keys=obs_keys)
    return SessionLabels(seg_episode=np.asarray(window_index, np.int64)[episode], seg_start=start, pairs=table,
                         thresholds=replace(crowd.thresholds[0], mean_return_source=mean_return_source),
                         step=step)
