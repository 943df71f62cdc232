"""Query selection as in PEBBLE: draw N_init = factor x N candidate pairs uniformly, score them with a
reward-model ensemble, keep the N with the highest score.

- ``disagreement``: the standard deviation over ensemble members of P(second segment preferred).
- ``entropy``: each member's entropy of its preference distribution, averaged over members.

Uniform sampling (B-Pref) lives here too: it draws the candidates. The model is a
``prefdata.reward_model.RewardModelProtocol``, of which the sampler uses ``obs_dim``, ``act_dim`` and
``preference_prob_members(obs0, act0, obs1, act1) -> (M, N)`` (obs: (N, H, obs_dim), act: (N, H, act_dim)),
e.g. ``reward_learning.load(run_dir)``.
"""

from __future__ import annotations

import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.episodes import EpisodeSet
from prefdata.reward_model import RewardModelProtocol

QUERY_METHODS = ("uniform", "disagreement", "entropy")
_DRAW_CHUNK = 1 << 16
"""Segment starts drawn at once: the generator's stream is the same as in one call."""


def sample_segments(pool: EpisodeSet, n: int, H: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Uniform segments, as B-Pref: an episode uniformly among those at least H long, then a start
    uniformly in [0, T_e - H]. Returns (episode, start): (n,) int64 each."""
    long_enough = np.flatnonzero(pool.lengths >= H)
    if len(long_enough) == 0:
        raise PrefDataError(f"no episode in the pool is at least {H} steps long (the segment length)")
    episode = long_enough[rng.integers(len(long_enough), size=n)].astype(np.int64, copy=False)
    start = np.empty(n, np.int64)
    # Drawn a chunk at a time (the generator's stream is the same as in one call) so that 10M pairs
    # hold no (2N,) temporaries beyond the result.
    for a in range(0, n, _DRAW_CHUNK):
        start[a:a + _DRAW_CHUNK] = rng.integers(0, pool.lengths[episode[a:a + _DRAW_CHUNK]] - H + 1)
    return episode, start


def disagreement_scores(probs: np.ndarray) -> np.ndarray:
    """probs (M, N) -> (N,) std over members."""
    return np.asarray(probs, dtype=np.float64).std(axis=0)


def entropy_scores(probs: np.ndarray) -> np.ndarray:
    """probs (M, N) -> (N,) mean over members of the binary entropy (nats) of each member's P."""
    p = np.clip(np.asarray(probs, dtype=np.float64), 1e-12, 1 - 1e-12)
    return (-(p * np.log(p) + (1 - p) * np.log(1 - p))).mean(axis=0)


def query_scores(method: str, probs: np.ndarray) -> np.ndarray:
    probs = np.asarray(probs)
    if probs.ndim != 2 or probs.shape[0] < 1:
        raise PrefDataError(f"preference probabilities must be (members, pairs), got shape {probs.shape}")
    if not np.all(np.isfinite(probs)) or probs.min() < 0 or probs.max() > 1:
        raise PrefDataError("preference probabilities must be finite and in [0, 1]")
    if method == "disagreement":
        return disagreement_scores(probs)
    if method == "entropy":
        return entropy_scores(probs)
    raise PrefDataError(f"unknown query selection {method!r}; choose one of {', '.join(QUERY_METHODS)}")


def select_queries(method: str, probs: np.ndarray, n: int) -> np.ndarray:
    """Indices (n,) int64 of the ``n`` candidates with the highest score, best first (ties: lower index)."""
    scores = query_scores(method, probs)
    if n > len(scores):
        raise PrefDataError(f"cannot select {n} queries from {len(scores)} candidates")
    return np.argsort(-scores, kind="stable")[:n].astype(np.int64)


def choose_segments(pool: EpisodeSet, n: int, H: int, rng: np.random.Generator, method: str,
                    model: RewardModelProtocol, factor: int = 10, chunk: int = 1024):
    """2n segments (pairs (2i, 2i + 1)) chosen among ``factor * n`` uniform candidate pairs.

    Returns (episode, start): (2n,) int64 each, and a dict describing the selection."""
    if model.obs_dim != pool.obs_dim or model.act_dim != pool.act_dim:
        raise PrefDataError(f"the reward model takes obs_dim {model.obs_dim}, act_dim {model.act_dim}; "
                            f"the pool has {pool.obs_dim}, {pool.act_dim}")
    n_candidates = factor * n
    episode, start = sample_segments(pool, 2 * n_candidates, H, rng)
    steps = pool.segment_steps(episode, start, H).reshape(n_candidates, 2, H)
    probs = []
    for a in range(0, n_candidates, chunk):
        s = steps[a:a + chunk]
        p = np.asarray(model.preference_prob_members(pool.obs[s[:, 0]], pool.act[s[:, 0]],
                                                     pool.obs[s[:, 1]], pool.act[s[:, 1]]))
        if p.ndim != 2 or p.shape[1] != len(s):
            raise PrefDataError(f"the reward model returned shape {p.shape} for {len(s)} pairs; expected (M, {len(s)})")
        probs.append(p)
    chosen = select_queries(method, np.concatenate(probs, axis=1), n)
    pick = np.stack([2 * chosen, 2 * chosen + 1], axis=1).ravel()
    return episode[pick], start[pick], {"method": method, "n_candidates": n_candidates, "factor": factor}
