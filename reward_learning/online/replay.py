"""The online run's replay buffer: SAC's transitions plus what PEBBLE needs beside them.

SAC samples from ``transitions`` (a ``prefdata.rl.buffer.ReplayBuffer`` whose ``reward`` column holds the
LEARNED reward). Beside it, per step: the true reward and Meta-world's success flag (measured,
shown to the teacher, never to the agent), and the episode each step belongs to, so that queries
can be cut from the agent's recent episodes. Nothing is evicted: the capacity must cover the run,
as in PEBBLE (1M transitions for 1M steps), so every queried episode stays whole.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.episodes import EpisodeSet
from prefdata.rl.buffer import Batch, ReplayBuffer

RewardFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""(obs (n, obs_dim), act (n, act_dim)) -> (n,) per-step reward."""


class OnlineBuffer:
    """Transitions of one run in time order. obs, next_obs: (C, obs_dim); act: (C, act_dim);
    learned reward (``transitions.reward``), true_reward: (C,) float32; success: (C,) bool."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int):
        if capacity < 1:
            raise PrefDataError(f"replay buffer: capacity must be >= 1, got {capacity}")
        self.transitions = ReplayBuffer(capacity, obs_dim, act_dim)
        self.true_reward = np.zeros(capacity, np.float32)
        self.success = np.zeros(capacity, bool)
        self._starts: list[int] = []
        self._seeds: list[int] = []

    @property
    def size(self) -> int:
        return self.transitions.size

    @property
    def capacity(self) -> int:
        return self.transitions.capacity

    @property
    def obs(self) -> np.ndarray:
        """(size, obs_dim) float32 states, in time order."""
        return self.transitions.obs[:self.size]

    @property
    def n_episodes(self) -> int:
        """Episodes started, the running one included."""
        return len(self._starts)

    def start_episode(self, seed: int) -> None:
        self._starts.append(self.size)
        self._seeds.append(int(seed))

    def add(self, obs: np.ndarray, act: np.ndarray, learned_reward: float, true_reward: float, success: bool,
            next_obs: np.ndarray) -> None:
        """One step of the running episode. DMControl and Meta-world episodes end only at their time
        limit, so every transition bootstraps (PEBBLE's ``not_done_no_max``)."""
        if not self._starts:
            raise PrefDataError("replay buffer: start_episode before adding steps")
        if self.size >= self.capacity:
            raise PrefDataError(f"replay buffer: full at {self.capacity} transitions; the capacity must "
                                "cover the whole run")
        i = self.size
        self.true_reward[i] = true_reward
        self.success[i] = success
        self.transitions.add(obs, act, learned_reward, next_obs, False)

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        return self.transitions.sample(batch_size, rng)

    def episode_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(start, length): (E,) int64 each, over every episode started (the running one may be short)."""
        starts = np.asarray(self._starts, dtype=np.int64)
        ends = np.append(starts[1:], self.size)
        return starts, ends - starts

    def relabel(self, reward: RewardFn, chunk: int = 8192) -> None:
        """Replace the learned reward of EVERY stored transition by ``reward(obs, act)``, in chunks of
        ``chunk`` rows so the model's activations stay small."""
        t = self.transitions
        for a in range(0, self.size, chunk):
            b = min(a + chunk, self.size)
            t.reward[a:b] = np.asarray(reward(t.obs[a:b], t.act[a:b]), dtype=np.float32).reshape(b - a)

    def episodes(self, index: np.ndarray, policy_name: str, with_success: bool = False) -> EpisodeSet:
        """Episodes ``index`` ((E,) int into the started ones) as an EpisodeSet with their TRUE
        reward (and success flags if ``with_success``), for the teacher and for writing a dataset."""
        starts, lengths = self.episode_bounds()
        index = np.asarray(index, dtype=np.int64)
        if index.size == 0:
            raise PrefDataError("replay buffer: no episodes selected")
        if np.any(lengths[index] < 1):
            raise PrefDataError("replay buffer: a selected episode has no steps yet")
        steps = np.concatenate([np.arange(starts[e], starts[e] + lengths[e]) for e in index])
        t = self.transitions
        return EpisodeSet(obs=t.obs[steps], act=t.act[steps], reward=self.true_reward[steps],
                          offsets=np.concatenate([[0], np.cumsum(lengths[index])]),
                          source_policy=np.array([f"{policy_name}-episode{e}" for e in index]),
                          source_seed=np.array([self._seeds[e] for e in index], dtype=np.int64),
                          success=self.success[steps] if with_success else None)

    def arrays(self) -> dict[str, np.ndarray]:
        """The filled part, for a checkpoint."""
        n = self.size
        out = {f"transitions/{k}": v for k, v in self.transitions.arrays().items()}
        out.update(true_reward=self.true_reward[:n], success=self.success[:n],
                   episode_starts=np.asarray(self._starts, np.int64), episode_seeds=np.asarray(self._seeds, np.int64))
        return out

    def load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        self.transitions.load_arrays({k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith("transitions/")})
        n = self.size
        self.true_reward[:n] = arrays["true_reward"]
        self.success[:n] = arrays["success"]
        self._starts = [int(s) for s in arrays["episode_starts"]]
        self._seeds = [int(s) for s in arrays["episode_seeds"]]
