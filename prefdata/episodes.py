"""Episodes stored flat: the in-memory form of a segment pool or a held-out set.

All episodes' steps are concatenated; ``offsets[e]:offsets[e + 1]`` is episode ``e``. Segments are
cut from this store by (episode, start) and never copied into the dataset file.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from prefdata.common.errors import PrefDataError


class Episode(NamedTuple):
    """One episode. ``obs: (T, obs_dim) float32``, ``act: (T, act_dim) float32``,
    ``reward: (T,) float32``, ``success: (T,) bool or None``, ``physics: (T, P) float64 or None``."""

    obs: np.ndarray
    act: np.ndarray
    reward: np.ndarray
    success: np.ndarray | None
    physics: np.ndarray | None
    source_policy: str
    source_seed: int


@dataclass
class EpisodeSet:
    """Episodes concatenated along time.

    obs: (S, obs_dim) float32; act: (S, act_dim) float32; reward: (S,) float32 true per-step reward;
    offsets: (E + 1,) int64, offsets[0] == 0, offsets[-1] == S;
    source_policy: (E,) str, the policy (snapshot) that produced each episode;
    source_seed: (E,) int64, the simulator seed of each episode;
    success: (S,) bool, Meta-world's per-step success flag, or None;
    physics: (S, P) float64, simulator state per step (qpos then qvel) for rendering, or None.
    """

    obs: np.ndarray
    act: np.ndarray
    reward: np.ndarray
    offsets: np.ndarray
    source_policy: np.ndarray
    source_seed: np.ndarray
    success: np.ndarray | None = None
    physics: np.ndarray | None = None
    physics_layout: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.obs = np.ascontiguousarray(self.obs, dtype=np.float32)
        self.act = np.ascontiguousarray(self.act, dtype=np.float32)
        self.reward = np.ascontiguousarray(self.reward, dtype=np.float32)
        self.offsets = np.asarray(self.offsets, dtype=np.int64)
        self.source_policy = np.asarray(self.source_policy, dtype=object).astype(str)
        self.source_seed = np.asarray(self.source_seed, dtype=np.int64)
        steps = self.offsets[-1] if len(self.offsets) else 0
        if self.obs.ndim != 2 or self.act.ndim != 2 or self.reward.ndim != 1:
            raise PrefDataError(
                f"episodes: obs must be (S, obs_dim), act (S, act_dim), reward (S,); got "
                f"{self.obs.shape}, {self.act.shape}, {self.reward.shape}")
        if not (len(self.obs) == len(self.act) == len(self.reward) == steps):
            raise PrefDataError(
                f"episodes: obs, act and reward must have offsets[-1] = {steps} steps; got "
                f"{len(self.obs)}, {len(self.act)}, {len(self.reward)}")
        if len(self.offsets) < 1 or self.offsets[0] != 0 or np.any(np.diff(self.offsets) <= 0):
            raise PrefDataError("episodes: offsets must start at 0 and strictly increase")
        n = len(self.offsets) - 1
        if len(self.source_policy) != n or len(self.source_seed) != n:
            raise PrefDataError(
                f"episodes: source_policy and source_seed need one entry per episode ({n})")
        if self.success is not None:
            self.success = np.asarray(self.success, dtype=bool)
            if self.success.shape != (steps,):
                raise PrefDataError(f"episodes: success must be ({steps},), got {self.success.shape}")
        if self.physics is not None:
            self.physics = np.asarray(self.physics, dtype=np.float64)
            if self.physics.ndim != 2 or len(self.physics) != steps:
                raise PrefDataError(
                    f"episodes: physics must be ({steps}, P), got {self.physics.shape}")
        for name in ("obs", "act", "reward"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise PrefDataError(f"episodes: {name} contains NaN or infinite values")

    @property
    def n_episodes(self) -> int:
        return len(self.offsets) - 1

    @property
    def n_steps(self) -> int:
        return int(self.offsets[-1])

    @property
    def lengths(self) -> np.ndarray:
        """(E,) int64 steps per episode."""
        return np.diff(self.offsets)

    @property
    def obs_dim(self) -> int:
        return self.obs.shape[1]

    @property
    def act_dim(self) -> int:
        return self.act.shape[1]

    def returns(self) -> np.ndarray:
        """(E,) float64 undiscounted true return of every episode."""
        return np.add.reduceat(self.reward.astype(np.float64), self.offsets[:-1])

    def episode(self, e: int) -> Episode:
        a, b = self.offsets[e], self.offsets[e + 1]
        return Episode(
            obs=self.obs[a:b], act=self.act[a:b], reward=self.reward[a:b],
            success=None if self.success is None else self.success[a:b],
            physics=None if self.physics is None else self.physics[a:b],
            source_policy=str(self.source_policy[e]), source_seed=int(self.source_seed[e]))

    def __iter__(self) -> Iterator[Episode]:
        return (self.episode(e) for e in range(self.n_episodes))

    def segment_steps(self, episode: np.ndarray, start: np.ndarray, length: int) -> np.ndarray:
        """Flat step indices of segments. episode, start: (N,) int -> (N, length) int64."""
        episode = np.asarray(episode, dtype=np.int64)
        start = np.asarray(start, dtype=np.int64)
        return (self.offsets[episode] + start)[:, None] + np.arange(length, dtype=np.int64)

    @classmethod
    def from_episodes(cls, episodes: Sequence[Episode], physics_layout: dict | None = None) -> EpisodeSet:
        """Concatenate a list of ``Episode``s."""
        if not episodes:
            raise PrefDataError("episodes: need at least one episode")
        lengths = [len(e.reward) for e in episodes]
        has_success = all(e.success is not None for e in episodes)
        has_physics = all(e.physics is not None for e in episodes)
        return cls(
            obs=np.concatenate([e.obs for e in episodes]),
            act=np.concatenate([e.act for e in episodes]),
            reward=np.concatenate([e.reward for e in episodes]),
            offsets=np.concatenate([[0], np.cumsum(lengths)]),
            source_policy=np.array([e.source_policy for e in episodes], dtype=object),
            source_seed=np.array([e.source_seed for e in episodes], dtype=np.int64),
            success=np.concatenate([e.success for e in episodes]) if has_success else None,
            physics=np.concatenate([e.physics for e in episodes]) if has_physics else None,
            physics_layout=physics_layout or {},
        )
