"""PEBBLE's unsupervised pre-training reward: a particle estimate of state entropy.

The intrinsic reward of a state is its distance to its k-th nearest neighbour (k = 5) among the
states in the replay buffer, divided by a running standard deviation of those distances, so the
agent is pushed towards states it has rarely seen (Lee et al. 2021, PEBBLE section 4.1).
"""

from __future__ import annotations

import numpy as np
import torch

from prefdata.common.errors import PrefDataError


def knn_distance(x: torch.Tensor, ref: torch.Tensor, k: int, chunk: int = 10000) -> torch.Tensor:
    """Euclidean distance from each row of ``x`` to its k-th nearest row of ``ref``.

    x: (B, D), ref: (M, D) with M >= k -> (B,). ``ref`` is scanned in chunks of ``chunk`` rows and
    only the k smallest distances per row are kept, so memory is O(B * chunk), not O(B * M).
    A point of ``x`` that is also in ``ref`` counts itself (distance 0): pass k + 1 to skip it.
    """
    if x.ndim != 2 or ref.ndim != 2 or x.shape[1] != ref.shape[1]:
        raise PrefDataError(f"knn: x must be (B, D) and ref (M, D), got {tuple(x.shape)} and {tuple(ref.shape)}")
    if k < 1 or len(ref) < k:
        raise PrefDataError(f"knn: need k >= 1 and at least k = {k} reference points, got {len(ref)}")
    best = torch.full((len(x), 0), float("inf"), dtype=x.dtype)
    for a in range(0, len(ref), chunk):
        d = torch.cdist(x, ref[a:a + chunk])  # (B, c)
        best = torch.cat([best, d], dim=1).topk(min(k, best.shape[1] + d.shape[1]), dim=1, largest=False).values
    return best[:, k - 1]


class RunningMeanStd:
    """Running mean and variance of a scalar stream, merged batch by batch (Chan et al.'s parallel
    formula), starting as PEBBLE's from mean 0, variance 1 and a pseudo-count of 1e-4."""

    def __init__(self, epsilon: float = 1e-4):
        self.mean = 0.0
        self.var = 1.0
        self.count = float(epsilon)

    def update(self, values: np.ndarray) -> None:
        """values: (B,) any float."""
        values = np.asarray(values, dtype=np.float64).reshape(-1)
        if values.size == 0:
            return
        b_mean, b_var, b_count = float(values.mean()), float(values.var()), float(values.size)
        total = self.count + b_count
        delta = b_mean - self.mean
        m2 = self.var * self.count + b_var * b_count + delta**2 * self.count * b_count / total
        self.mean += delta * b_count / total
        self.var = m2 / total
        self.count = total

    @property
    def std(self) -> float:
        return float(np.sqrt(self.var))

    def state_dict(self) -> dict:
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, state: dict) -> None:
        self.mean, self.var, self.count = float(state["mean"]), float(state["var"]), float(state["count"])


class StateEntropyReward:
    """The intrinsic reward of sampled states against the whole buffer.

    ``__call__(obs (B, D), buffer_obs (M, D)) -> (B,) float32``: k-NN distance (the sampled states
    lie in the buffer, so the (k+1)-th nearest buffer state is the k-th other one), divided by the
    running std of all distances seen so far, which is updated with this batch first (as PEBBLE).
    """

    def __init__(self, k: int = 5, chunk: int = 10000):
        if k < 1:
            raise PrefDataError(f"state entropy: k must be >= 1, got {k}")
        self.k = k
        self.chunk = chunk
        self.stats = RunningMeanStd()

    def __call__(self, obs: torch.Tensor, buffer_obs: torch.Tensor) -> torch.Tensor:
        dist = knn_distance(obs, buffer_obs, self.k + 1, self.chunk)
        self.stats.update(dist.numpy())
        return (dist / self.stats.std).to(torch.float32)
