"""Synthetic episodes with a known nonlinear reward: instant, deterministic, no simulator.

States follow a mean-reverting random walk whose drift depends on a per-episode ``skill`` in [0, 1],
so episodes (and segments) span bad to good behaviour as a real pool does. The true reward is a
fixed nonlinear function of (state, action) that an MLP can learn.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.episodes import EpisodeSet

_REWARD_SEED = 20240601  # fixes the reward's random directions: part of the environment's definition


def _directions(obs_dim: int, act_dim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    g = np.random.default_rng(_REWARD_SEED + 1000 * obs_dim + act_dim)
    u = g.standard_normal(obs_dim)
    w = g.standard_normal(obs_dim)
    v = g.standard_normal(act_dim)
    return u / np.linalg.norm(u), w / np.linalg.norm(w), v / np.linalg.norm(v)


def true_reward(obs: np.ndarray, act: np.ndarray) -> np.ndarray:
    """The synthetic task's reward. obs: (..., obs_dim), act: (..., act_dim) -> (...,) float32."""
    obs = np.asarray(obs, dtype=np.float64)
    act = np.asarray(act, dtype=np.float64)
    u, w, v = _directions(obs.shape[-1], act.shape[-1])
    r = 1.0 + np.tanh(obs @ u) + 0.5 * np.sin(2.0 * (obs @ w)) + 0.3 * np.tanh(act @ v) - 0.2 * np.mean(act**2, axis=-1)
    return r.astype(np.float32)


@dataclass
class SyntheticSource:
    """The ``synthetic`` environment: an episode source with the same interface as the simulators."""

    obs_dim: int = 8
    act_dim: int = 2
    episode_length: int = 200
    name: str = "synthetic"
    domain: str = "synthetic"
    default_segment_length: int = 25

    def __post_init__(self) -> None:
        if self.obs_dim < 1 or self.act_dim < 1 or self.episode_length < 2:
            raise PrefDataError("synthetic: obs_dim, act_dim must be >= 1 and episode_length >= 2")

    @property
    def env_id(self) -> str:
        return f"synthetic-v1-o{self.obs_dim}-a{self.act_dim}-T{self.episode_length}"

    @property
    def obs_keys(self) -> list[str]:
        return [f"state[{self.obs_dim}]"]

    def describe(self) -> dict:
        return {"kind": "synthetic", "obs_dim": self.obs_dim, "act_dim": self.act_dim,
                "episode_length": self.episode_length, "reward": "prefdata.synthetic.true_reward"}

    def episodes(self, n: int, seed: int, split: str = "pool", progress: bool = False) -> EpisodeSet:
        """``n`` episodes; episode ``i`` is a pure function of (seed, i)."""
        if n < 1:
            raise PrefDataError(f"synthetic: need n >= 1 episodes, got {n}")
        T, d, k = self.episode_length, self.obs_dim, self.act_dim
        u, _, v = _directions(d, k)
        obs = np.empty((n, T, d), np.float32)
        act = np.empty((n, T, k), np.float32)
        seeds = np.empty(n, np.int64)
        skills = np.empty(n)
        for i in range(n):
            seeds[i] = int(np.random.SeedSequence([seed, i]).generate_state(1)[0])
            g = np.random.default_rng(seeds[i])
            skill = g.random()
            skills[i] = skill
            s = g.standard_normal(d)
            target = (4.0 * skill - 2.0) * u
            for t in range(T):
                obs[i, t] = s
                s = s + 0.1 * (target - s) + 0.3 * g.standard_normal(d)
            noise = g.standard_normal((T, k))
            act[i] = np.tanh((1.0 - skill) * noise + 2.0 * skill * v)
        reward = true_reward(obs, act)
        return EpisodeSet(
            obs=obs.reshape(n * T, d), act=act.reshape(n * T, k), reward=reward.reshape(n * T),
            offsets=np.arange(n + 1, dtype=np.int64) * T,
            source_policy=np.array([f"synthetic-skill-{s:.3f}" for s in skills]), source_seed=seeds)
