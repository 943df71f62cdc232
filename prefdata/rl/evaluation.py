"""Evaluation on the simulator with fixed seeds, and the episode seeds every RL command shares.

Episode ``i`` of stream ``kind`` has simulator seed ``SeedSequence([seed, kind, i])``: kind 1 for
training episodes, kind 2 for evaluation episodes (so evaluations never replay a training episode
and every evaluation of a run uses the same episodes). Pool episodes use ``SeedSequence([seed, i])``
(``prefdata.rollouts.collect``), a stream of their own.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from prefdata.episodes import Episode
from prefdata.rollouts import Behaviour, rollout

TRAIN, EVAL = 1, 2
"""Seed kinds of training and evaluation episodes."""


def episode_seed(seed: int, kind: int, i: int) -> int:
    """Simulator seed of episode ``i`` of stream ``kind`` (TRAIN or EVAL) of a run seeded ``seed``."""
    return int(np.random.SeedSequence([seed, kind, i]).generate_state(1)[0])


RewardFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""(obs (T, obs_dim), act (T, act_dim)) -> (T,) per-step learned reward."""


def evaluate(env, behaviour: Behaviour, n: int, seed: int, reward: RewardFn | None = None,
             record_physics: bool = False) -> tuple[dict, list[Episode]]:
    """Run ``behaviour`` for ``n`` episodes with the evaluation seeds of ``seed``.

    Returns the statistics ``{"return_mean", "return_std", "success_rate", "learned_return",
    "episodes"}`` (success: any successful step; learned return: the mean of ``reward`` summed over
    each episode, NaN without one) and the episodes themselves."""
    episodes = [rollout(env, behaviour, episode_seed(seed, EVAL, i), record_physics) for i in range(n)]
    returns = [float(e.reward.sum(dtype=np.float64)) for e in episodes]
    success = [bool(e.success is not None and e.success.any()) for e in episodes]
    learned = [float(np.sum(reward(e.obs, e.act))) if reward is not None else math.nan for e in episodes]
    stats = {"return_mean": float(np.mean(returns)), "return_std": float(np.std(returns)),
             "success_rate": float(np.mean(success)), "learned_return": float(np.mean(learned)), "episodes": n}
    return stats, episodes


def deterministic(name: str, act: Callable[[np.ndarray], np.ndarray]) -> Behaviour:
    """A Behaviour of a deterministic policy ``act(obs) -> action``."""
    return Behaviour(name, lambda obs, rng: act(obs))
