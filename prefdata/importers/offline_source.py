"""Offline datasets as episode sources, so ``prefdata generate --source minari:ID`` (or
``d4rl:PATH``) labels their episodes with any of our teachers.

Pool / held-out split: a fixed permutation of the dataset's episodes (seed ``SPLIT_SEED``, not
the run's seed, so that the two never overlap whatever seeds ``generate`` passes) puts the first
round(heldout_fraction * E) episodes in the held-out split and the rest in the pool.
``episodes(n, seed, split)`` returns n of that split's episodes, drawn without replacement with
``seed`` and kept in dataset order; all of them when the split has n or fewer.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.episodes import EpisodeSet
from prefdata.importers.interface import DEFAULT_HELDOUT_FRACTION, take_episodes

SPLIT_SEED = 0
DEFAULT_SEGMENT_LENGTH = 50


@dataclass
class OfflineSource:
    """The episodes of a Minari dataset (``kind`` 'minari', ``location`` an id or path) or a D4RL
    file (``kind`` 'd4rl'), split into pool and held-out episodes."""

    kind: str
    location: str
    heldout_fraction: float = DEFAULT_HELDOUT_FRACTION
    reader: str = "auto"
    name: str = field(init=False)
    domain: str = field(init=False)
    obs_dim: int = field(init=False)
    act_dim: int = field(init=False)
    episode_length: int = field(init=False)
    default_segment_length: int = field(init=False)

    def __post_init__(self) -> None:
        if not self.location:
            raise PrefDataError(f"{self.kind}: give a dataset after the colon, e.g. {self.kind}:PATH")
        if not 0.0 <= self.heldout_fraction < 1.0:
            raise PrefDataError(f"held-out fraction must lie in [0, 1), got {self.heldout_fraction}")
        if self.kind == "minari":
            from prefdata.importers.minari_storage import read_minari

            self._all, info = read_minari(self.location, self.reader)
            self._id, self._keys = info["dataset_id"], info["obs_keys"]
        elif self.kind == "d4rl":
            from prefdata.importers.d4rl import read_d4rl

            data = read_d4rl(self.location)
            self._all, self._id, self._keys = data.episodes(), data.path.stem, ["observations"]
        else:
            raise PrefDataError(f"unknown offline source kind {self.kind!r}; use minari:ID or d4rl:PATH")
        E = self._all.n_episodes
        order = np.random.default_rng(SPLIT_SEED).permutation(E)
        k = min(int(round(self.heldout_fraction * E)), E - 1)
        self._split = {"heldout": np.sort(order[:k]), "pool": np.sort(order[k:])}
        self.name = f"{self.kind}:{self.location}"
        self.domain = self.kind
        self.obs_dim, self.act_dim = self._all.obs_dim, self._all.act_dim
        self.episode_length = int(self._all.lengths.max())
        self.default_segment_length = min(DEFAULT_SEGMENT_LENGTH, self.episode_length)

    @property
    def env_id(self) -> str:
        return self._id

    @property
    def obs_keys(self) -> list[str]:
        return list(self._keys)

    def describe(self) -> dict:
        return {"kind": self.kind, "location": self.location, "dataset_id": self._id,
                "n_episodes": self._all.n_episodes, "n_pool_candidates": len(self._split["pool"]),
                "n_heldout_candidates": len(self._split["heldout"]), "heldout_fraction": self.heldout_fraction,
                "split_seed": SPLIT_SEED}

    def episodes(self, n: int, seed: int, split: str = "pool", progress: bool = False) -> EpisodeSet:
        """Up to ``n`` episodes of ``split`` ('pool' or 'heldout')."""
        if split not in self._split:
            raise PrefDataError(f"split must be 'pool' or 'heldout', got {split!r}")
        available = self._split[split]
        if len(available) == 0:
            raise PrefDataError(f"{self.name}: no {split} episodes (the dataset has {self._all.n_episodes}); "
                                "pass --heldout 0 or use a larger dataset")
        if n < len(available):
            available = np.sort(np.random.default_rng(seed).choice(available, size=n, replace=False))
        return take_episodes(self._all, available)
