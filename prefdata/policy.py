"""Policy snapshots: an SAC actor's weights in a safetensors file, run forward in numpy.

A snapshot holds ``w0, b0, w1, b1, ...`` (float32, w: (out, in)) and string metadata: format, env,
env_id, obs_dim, act_dim, hidden, train_step, eval_return, eval_success, log_std bounds. Running it in
numpy costs ~20 us per step against ~130 us for a batch-1 torch forward, which keeps rollouts close
to the simulator's own step rate.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from prefdata.common.atomic import atomic_path, write_bytes
from prefdata.common.errors import PrefDataError

SNAPSHOT_FORMAT = "prefdata-actor-v1"


@dataclass
class NumpyPolicy:
    """A tanh-squashed Gaussian MLP actor. ``weights``: [(W (out, in), b (out,)), ...] float32."""

    name: str
    weights: list[tuple[np.ndarray, np.ndarray]]
    obs_dim: int
    act_dim: int
    log_std_min: float = -5.0
    log_std_max: float = 2.0
    meta: dict | None = None

    def __post_init__(self) -> None:
        if self.weights[0][0].shape[1] != self.obs_dim or self.weights[-1][0].shape[0] != 2 * self.act_dim:
            raise PrefDataError(f"policy {self.name}: weights do not map obs_dim {self.obs_dim} to "
                                f"2 x act_dim {self.act_dim}")
        # Transposed once so that the forward pass is x @ W + b on a row vector.
        self._layers = [(np.ascontiguousarray(w.T, dtype=np.float64), b.astype(np.float64)) for w, b in self.weights]

    @classmethod
    def from_arrays(cls, name: str, arrays: dict[str, np.ndarray], obs_dim: int, act_dim: int,
                    log_std_min: float = -5.0, log_std_max: float = 2.0) -> NumpyPolicy:
        """From an agent's ``actor_arrays()`` (``w0, b0, w1, b1, ...``), as a snapshot file holds them."""
        layers = [(arrays[f"w{i}"], arrays[f"b{i}"]) for i in range(len(arrays) // 2)]
        return cls(name, layers, obs_dim, act_dim, log_std_min, log_std_max)

    def _head(self, obs: np.ndarray) -> np.ndarray:
        """obs (..., obs_dim) -> the last layer's output (..., 2 * act_dim): mean, then raw log-std."""
        x = np.asarray(obs, dtype=np.float64)
        last = len(self._layers) - 1
        for i, (w, b) in enumerate(self._layers):
            x = x @ w
            x += b
            if i < last:
                np.maximum(x, 0.0, out=x)
        return x

    def distribution(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """obs (..., obs_dim) -> pre-tanh mean and std (..., act_dim)."""
        x = self._head(obs)
        mean, log_std = x[..., :self.act_dim], x[..., self.act_dim:]
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (np.tanh(log_std) + 1)
        return mean, np.exp(log_std)

    def act(self, obs: np.ndarray, rng: np.random.Generator | None = None, stochastic: bool = False) -> np.ndarray:
        """obs (obs_dim,) -> action (act_dim,) float32 in [-1, 1]: tanh(mean), or a sample if stochastic."""
        if not stochastic:
            # The std is not needed for tanh(mean): two element-wise passes a step fewer.
            return np.tanh(self._head(obs)[..., :self.act_dim]).astype(np.float32)
        if rng is None:
            raise PrefDataError("a stochastic policy needs an rng")
        mean, std = self.distribution(obs)
        return np.tanh(mean + std * rng.standard_normal(mean.shape)).astype(np.float32)


def save_snapshot(path: str | os.PathLike, arrays: dict[str, np.ndarray], meta: dict) -> Path:
    """Write actor weights and their metadata atomically (temp file, then rename)."""
    from safetensors.numpy import save

    path = Path(path)
    data = save({k: np.ascontiguousarray(v, dtype=np.float32) for k, v in arrays.items()},
                metadata={"format": SNAPSHOT_FORMAT, **{k: json.dumps(v) for k, v in meta.items()}})
    with atomic_path(path, force=True) as tmp:
        write_bytes(tmp, sorted_metadata(data), "policy snapshot")
    return path


def sorted_metadata(data: bytes) -> bytes:
    """A safetensors file's bytes with its metadata in key order: safetensors writes a metadata table
    of several keys in hash order, which differs between processes, so the same snapshot gave other
    bytes on another run. The header stays compact JSON padded with spaces to 8 bytes, as written."""
    n = int.from_bytes(data[:8], "little")
    header = json.loads(data[8:8 + n])
    if "__metadata__" in header:
        header["__metadata__"] = dict(sorted(header["__metadata__"].items()))
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    return len(text).to_bytes(8, "little") + text + data[8 + n:]


def load_snapshot(path: str | os.PathLike, name: str | None = None) -> NumpyPolicy:
    """A NumpyPolicy from a snapshot file; a missing, foreign or broken file raises PrefDataError."""
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise PrefDataError(f"policy snapshot {path} does not exist")
    try:
        with safe_open(str(path), framework="numpy") as f:
            raw = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as e:  # safetensors raises several types for truncated or foreign files
        raise PrefDataError(f"policy snapshot {path} is not a readable safetensors file ({e})") from None
    if raw.get("format") != SNAPSHOT_FORMAT:
        raise PrefDataError(f"policy snapshot {path} is not a prefdata actor (format {raw.get('format')!r})")
    try:
        meta = {k: json.loads(v) for k, v in raw.items() if k != "format"}
        n_layers = len(tensors) // 2
        weights = [(tensors[f"w{i}"], tensors[f"b{i}"]) for i in range(n_layers)]
        obs_dim, act_dim = int(meta["obs_dim"]), int(meta["act_dim"])
    except (KeyError, ValueError, TypeError) as e:
        raise PrefDataError(f"policy snapshot {path} has missing or broken metadata/weights ({e})") from None
    for i, (w, b) in enumerate(weights):
        if w.ndim != 2 or b.shape != (w.shape[0],) or (i and w.shape[1] != weights[i - 1][0].shape[0]):
            raise PrefDataError(f"policy snapshot {path}: layer {i} has inconsistent shapes {w.shape}, {b.shape}")
    return NumpyPolicy(name=name or path.stem, weights=weights, obs_dim=obs_dim, act_dim=act_dim,
                       log_std_min=float(meta.get("log_std_min", -5.0)),
                       log_std_max=float(meta.get("log_std_max", 2.0)), meta=meta)
