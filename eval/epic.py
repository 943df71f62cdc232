"""EPIC distance (Gleave et al., ICLR 2021) between two rewards, by sampling.

Each reward R(s, a, s') is first canonicalised, which removes potential shaping:

    C(R)(s, a, s') = R(s, a, s') + E[gamma R(s', A, S') - R(s, A, S') - gamma R(S, A, S')]

with S, S' ~ D_S and A ~ D_A independent; then EPIC = sqrt((1 - rho) / 2), rho the Pearson
correlation of the two canonical rewards over transitions drawn from D. 0: equal up to shaping and a
positive scale; 1: opposite.

Here (``epic_heldout``) D is uniform over the held-out episodes' transitions (s_t, a_t, s_t+1) inside an
episode, and D_S, D_A are the held-out states and actions, each uniform and drawn independently of the
other (the product of the held-out marginals, the paper's recommended coverage). The expectations use
the same N_COVERAGE samples (A_k, S'_k) for every transition and an independent set of states S_k for
the constant, so a shaped reward's canonical form differs from the original's by a constant only:
EPIC is exactly invariant to shaping, not only in expectation. gamma = 0.99, the discount of the SAC
agents the rewards are trained for.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from prefdata.episodes import EpisodeSet

TransitionReward = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""(obs (N, obs_dim), act (N, act_dim), next_obs (N, obs_dim)) -> (N,) rewards."""
GAMMA = 0.99
N_TRANSITIONS = 1000
N_COVERAGE = 256


def canonical(reward: TransitionReward, s: np.ndarray, a: np.ndarray, s2: np.ndarray, cov_a: np.ndarray,
              cov_s2: np.ndarray, cov_s: np.ndarray, gamma: float) -> np.ndarray:
    """C(R) on the transitions (s, a, s2) (N rows); cov_a, cov_s2, cov_s: (K, dim) coverage samples.
    Returns (N,) float64."""
    n, k = len(s), len(cov_a)

    def expected_from(x: np.ndarray) -> np.ndarray:
        """E over (A, S') of R(x_i, A, S') for each row x_i: (N,)."""
        xs = np.repeat(x, k, axis=0)
        r = reward(xs, np.tile(cov_a, (n, 1)), np.tile(cov_s2, (n, 1)))
        return np.asarray(r, dtype=np.float64).reshape(n, k).mean(1)

    const = float(np.mean(np.asarray(reward(cov_s, cov_a, cov_s2), dtype=np.float64)))
    r = np.asarray(reward(s, a, s2), dtype=np.float64)
    return r + gamma * expected_from(s2) - expected_from(s) - gamma * const


def pearson_distance(x: np.ndarray, y: np.ndarray) -> float:
    """sqrt((1 - rho) / 2); NaN where either side is constant (no correlation is defined)."""
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return math.nan
    rho = float(np.corrcoef(x, y)[0, 1])
    return math.sqrt(max(0.0, (1.0 - rho) / 2.0))


def epic_distance(reward_a: TransitionReward, reward_b: TransitionReward, episodes: EpisodeSet,
                  rng: np.random.Generator, gamma: float = GAMMA, n_transitions: int = N_TRANSITIONS,
                  n_coverage: int = N_COVERAGE) -> float:
    """EPIC between two rewards over the transitions of ``episodes`` (module docstring)."""
    starts = np.concatenate([np.arange(a, b - 1) for a, b in zip(episodes.offsets[:-1], episodes.offsets[1:])])
    t = rng.choice(starts, size=min(n_transitions, len(starts)), replace=False)
    cov_a = episodes.act[rng.integers(episodes.n_steps, size=n_coverage)]
    cov_s2 = episodes.obs[rng.integers(episodes.n_steps, size=n_coverage)]
    cov_s = episodes.obs[rng.integers(episodes.n_steps, size=n_coverage)]
    s, a, s2 = episodes.obs[t], episodes.act[t], episodes.obs[t + 1]
    ca, cb = (canonical(r, s, a, s2, cov_a, cov_s2, cov_s, gamma) for r in (reward_a, reward_b))
    return pearson_distance(ca, cb)


def state_action(fn: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> TransitionReward:
    """A reward of (obs, act) as a transition reward that ignores the next state."""
    return lambda s, a, s2: fn(s, a)
