"""The replay buffer: a ring of transitions in numpy arrays with torch views over the same memory.

``reward`` is a public numpy array, so a learned reward model can relabel it in place; sampling
draws indices from a numpy generator (its state goes into checkpoints) and gathers rows from the
torch views with ``index_select``: one gather per field, no per-batch numpy-to-torch conversion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import torch

from prefdata.common.errors import PrefDataError


class Batch(NamedTuple):
    """Transitions. obs, next_obs: (B, obs_dim); act: (B, act_dim); reward, not_done: (B, 1)."""

    obs: torch.Tensor
    act: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    not_done: torch.Tensor


_FIELDS = ("obs", "act", "reward", "next_obs", "not_done")


@dataclass
class ReplayBuffer:
    """A ring buffer of transitions. obs, next_obs: (C, obs_dim) float32; act: (C, act_dim); reward,
    not_done: (C,) float32 (numpy, writable; the torch views used for sampling share their memory)."""

    capacity: int
    obs_dim: int
    act_dim: int
    size: int = 0
    pos: int = 0
    obs: np.ndarray = field(init=False)
    act: np.ndarray = field(init=False)
    reward: np.ndarray = field(init=False)
    next_obs: np.ndarray = field(init=False)
    not_done: np.ndarray = field(init=False)
    source_index: np.ndarray | None = field(init=False, default=None)
    """(C,) the step each transition came from (``from_episodes``), else None."""

    def __post_init__(self) -> None:
        if self.capacity < 1:
            raise PrefDataError(f"replay buffer: capacity must be >= 1, got {self.capacity}")
        self.obs = np.zeros((self.capacity, self.obs_dim), np.float32)
        self.act = np.zeros((self.capacity, self.act_dim), np.float32)
        self.reward = np.zeros((self.capacity, 1), np.float32)[:, 0]
        self.next_obs = np.zeros((self.capacity, self.obs_dim), np.float32)
        self.not_done = np.zeros((self.capacity, 1), np.float32)[:, 0]
        # (C, 1) views for reward and not_done, so a gathered batch has the (B, 1) shape SAC uses.
        self._views = {"obs": torch.from_numpy(self.obs), "act": torch.from_numpy(self.act),
                       "reward": torch.from_numpy(self.reward[:, None]), "next_obs": torch.from_numpy(self.next_obs),
                       "not_done": torch.from_numpy(self.not_done[:, None])}

    def add(self, obs: np.ndarray, act: np.ndarray, reward: float, next_obs: np.ndarray, done: bool) -> None:
        i = self.pos
        self.obs[i], self.act[i], self.reward[i], self.next_obs[i] = obs, act, reward, next_obs
        self.not_done[i] = 0.0 if done else 1.0
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample_indices(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        """(batch_size,) int64 uniform over the filled part."""
        return rng.integers(0, self.size, size=batch_size)

    def gather(self, idx: np.ndarray) -> Batch:
        """The transitions at ``idx`` ((B,) int64) as a Batch of fresh tensors."""
        index = torch.from_numpy(np.asarray(idx, dtype=np.int64))
        v = self._views
        return Batch(*(torch.index_select(v[name], 0, index) for name in _FIELDS))

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        return self.gather(self.sample_indices(batch_size, rng))

    @classmethod
    def from_episodes(cls, obs: np.ndarray, act: np.ndarray, offsets: np.ndarray,
                      reward: np.ndarray | None = None) -> ReplayBuffer:
        """Every step of episodes stored back to back (obs (S, obs_dim), act (S, act_dim), episode
        ``e`` at ``offsets[e]:offsets[e + 1]``) that has a next step in its episode, as transitions
        that all bootstrap (the nine tasks end episodes only by their time limit); ``reward`` (S,)
        per step, zeros without it. The last step of each episode has no next observation and is
        left out. ``source_index`` maps each transition back to its step."""
        last = np.zeros(len(obs), bool)
        last[np.asarray(offsets[1:], np.int64) - 1] = True
        idx = np.flatnonzero(~last)
        if len(idx) == 0:
            raise PrefDataError("replay buffer: the episodes are one step long, so there are no transitions")
        buf = cls(len(idx), obs.shape[1], act.shape[1])
        buf.obs[:] = obs[idx]
        buf.act[:] = act[idx]
        buf.next_obs[:] = obs[idx + 1]
        if reward is not None:
            buf.reward[:] = np.asarray(reward, np.float32)[idx]
        buf.not_done[:] = 1.0
        buf.size, buf.pos = len(idx), 0
        buf.source_index = idx
        return buf

    def select(self, mask: np.ndarray) -> ReplayBuffer:
        """A new buffer of the filled part's transitions where ``mask`` ((size,) bool) is true, in
        their order (``source_index`` carried along)."""
        mask = np.asarray(mask, bool)
        if mask.shape != (self.size,):
            raise PrefDataError(f"replay buffer: the selection has shape {mask.shape}, the buffer {self.size} transitions")
        idx = np.flatnonzero(mask)
        if len(idx) == 0:
            raise PrefDataError("replay buffer: the selection keeps no transition")
        buf = ReplayBuffer(len(idx), self.obs_dim, self.act_dim)
        for name in _FIELDS:
            getattr(buf, name)[:] = getattr(self, name)[idx]
        buf.size, buf.pos = len(idx), 0
        buf.source_index = None if self.source_index is None else self.source_index[idx]
        return buf

    def arrays(self) -> dict[str, np.ndarray]:
        """The filled part, for a checkpoint."""
        n = self.size
        return {"obs": self.obs[:n], "act": self.act[:n], "reward": self.reward[:n],
                "next_obs": self.next_obs[:n], "not_done": self.not_done[:n],
                "pos": np.array(self.pos), "size": np.array(self.size)}

    def load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        n = int(arrays["size"])
        if n > self.capacity or arrays["obs"].shape[1:] != (self.obs_dim,) or arrays["act"].shape[1:] != (self.act_dim,):
            raise PrefDataError("checkpoint: the replay buffer does not match the env's dims or capacity")
        for name in _FIELDS:
            getattr(self, name)[:n] = arrays[name]
        self.size, self.pos = n, int(arrays["pos"])


def top_episodes(returns: np.ndarray, fraction: float) -> np.ndarray:
    """(E,) bool: the episodes whose return is at least the ``ceil(fraction * E)``-th largest (ties at
    the threshold kept, so equal returns keep every episode)."""
    k = max(1, math.ceil(fraction * len(returns) - 1e-9))
    threshold = np.sort(returns)[::-1][k - 1]
    return returns >= threshold


def top_episode_mask(buffer: ReplayBuffer, offsets: np.ndarray, raw: np.ndarray, fraction: float,
                     what: str) -> np.ndarray:
    """(N,) bool over the transitions of a buffer built from a pool's episodes (``offsets``):
    those of the episodes whose return under ``raw`` (one reward a transition) is in the top
    ``fraction`` (``top_episodes``), counted over the episodes that have transitions. %BC's and
    ``--keep-top``'s selection: ``reward-eval policy`` trains on it, and fine-tuning from such a run
    standardises its reward over it. A non-finite return is a PrefDataError naming ``what``."""
    if buffer.source_index is None:
        raise PrefDataError(f"{what}: the buffer was not built from a pool's episodes, so it has no episodes to rank")
    episode = np.searchsorted(np.asarray(offsets), np.asarray(buffer.source_index), side="right") - 1
    present = np.unique(episode)  # the episodes with transitions (all of them on the nine tasks)
    returns = np.bincount(episode, weights=raw, minlength=len(offsets) - 1)[present]
    if not np.isfinite(returns).all():
        raise PrefDataError(f"{what}: the reward gives non-finite episode returns, so --keep-top cannot rank them")
    kept = np.zeros(len(offsets) - 1, bool)
    kept[present[top_episodes(returns, fraction)]] = True
    return kept[episode]
