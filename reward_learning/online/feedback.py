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


@dataclass
class PoolPairLabels:
    """One session's queries that pair an agent segment (first) with a pool segment (second).
    agent_episode, agent_start: (Q,) int64 (episodes of the replay buffer); pool_step: (Q,) int64
    flat pool step where the pool segment begins; the K <= Q answered pairs: ``answered`` (K,)
    indices into the queries, label, oracle_label (K, 2), corrupted (K,) bool."""

    agent_episode: np.ndarray
    agent_start: np.ndarray
    pool_step: np.ndarray
    answered: np.ndarray
    label: np.ndarray
    oracle_label: np.ndarray
    corrupted: np.ndarray


def _segments_as_episodes(sets: Sequence[tuple[EpisodeSet, np.ndarray]], H: int) -> EpisodeSet:
    """The given segments (each set with its (N, H) flat steps) as episodes of H steps, in order."""
    obs = np.concatenate([s.obs[steps].reshape(-1, s.obs_dim) for s, steps in sets])
    act = np.concatenate([s.act[steps].reshape(-1, s.act_dim) for s, steps in sets])
    reward = np.concatenate([s.reward[steps].reshape(-1) for s, steps in sets])
    n = len(reward) // H
    return EpisodeSet(obs=obs, act=act, reward=reward, offsets=np.arange(n + 1, dtype=np.int64) * H,
                      source_policy=np.array(["segment"] * n, dtype=object), source_seed=np.zeros(n, np.int64))


def run_pool_session(window: EpisodeSet, window_index: np.ndarray, pool: EpisodeSet, n_query: int, H: int,
                     episode_length: int, annotator: Annotator, mean_return: float, query_rng: np.random.Generator,
                     teacher_rng: np.random.Generator, model: RewardModelProtocol | None, method: str = "disagreement",
                     init_factor: int = 10, obs_keys: Sequence[str] | None = None) -> PoolPairLabels:
    """``n_query`` queries of an agent segment against a pool segment (the reward run's dataset:
    known behaviour from bad to expert, true rewards), labelled by the same teacher. Candidates:
    ``init_factor * n_query`` uniform agent segments, each paired with a uniform pool segment, the
    ``n_query`` most uncertain kept (``method`` as the agent-agent queries; 'uniform' or no model:
    ``n_query`` uniform pairs)."""
    from prefdata.queries import select_queries as best

    k = n_query if model is None or method == "uniform" else init_factor * n_query
    a_ep, a_start = sample_segments(window, k, H, query_rng)
    p_ep, p_start = sample_segments(pool, k, H, query_rng)
    a_steps, p_steps = window.segment_steps(a_ep, a_start, H), pool.segment_steps(p_ep, p_start, H)
    if k > n_query:
        assert model is not None
        probs = model.preference_prob_members(window.obs[a_steps], window.act[a_steps], pool.obs[p_steps],
                                              pool.act[p_steps])
        keep = np.sort(best(method, probs, n_query))
        a_ep, a_start, a_steps, p_steps = a_ep[keep], a_start[keep], a_steps[keep], p_steps[keep]
    # pair q is segments (2q, 2q + 1) of the segments laid out as episodes: agent, then pool
    segments = _segments_as_episodes([(window, a_steps), (pool, p_steps)], H)
    n = len(a_ep)
    order = np.stack([np.arange(n), n + np.arange(n)], axis=1).reshape(-1)
    table, _, _ = label_segments(segments, order, np.zeros(2 * n, np.int64), H, [annotator], episode_length,
                                 teacher_rng, mean_return=mean_return, obs_keys=obs_keys)
    answered = table.seg[:, 0] // 2
    return PoolPairLabels(agent_episode=np.asarray(window_index, np.int64)[a_ep], agent_start=a_start,
                          pool_step=p_steps[:, 0], answered=answered.astype(np.int64), label=table.label,
                          oracle_label=table.oracle_label, corrupted=np.asarray(table.corrupted, bool))
