"""D4RL-format HDF5 files: episodes split at terminals and timeouts, and the ``qlearning_dataset`` view.

A file holds ``observations`` (N, d), ``actions`` (N, a), ``rewards`` (N,) or (N, 1), ``terminals``
and ``timeouts`` (N,) bool (optional extras are ignored). Episode e ends at the first step with
``terminals`` or ``timeouts`` set (that step included); the file's last steps form an episode too.

``d4rl.qlearning_dataset`` walks steps 0 .. N-2 and drops every step whose ``timeouts`` flag is
set; PT and Uni-RLHF label files index into that compacted array. ``qlearning_indices`` gives the
raw step behind each compacted index, so their segments are reproduced exactly.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.episodes import EpisodeSet
from prefdata.format import PairTable, link_problems
from prefdata.format.read import check_sizes
from prefdata.importers.interface import ImportConfig, Imported, Storage, choose_heldout, imported_attrs, one_source, split_heldout

REQUIRED = ("observations", "actions", "rewards", "terminals")


@dataclass
class D4RLData:
    """The arrays of one file. observations: (N, d) float32; actions: (N, a) float32; rewards: (N,)
    float32; terminals: (N,) bool; timeouts: (N,) bool or None when the file has none."""

    path: Path
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminals: np.ndarray
    timeouts: np.ndarray | None

    @property
    def n_steps(self) -> int:
        return len(self.rewards)

    def episode_offsets(self) -> np.ndarray:
        """(E + 1,) int64 episode boundaries: an episode ends at a terminal or timeout step."""
        done = self.terminals.copy()
        if self.timeouts is not None:
            done |= self.timeouts
        ends = np.flatnonzero(done) + 1
        if len(ends) == 0 or ends[-1] != self.n_steps:
            ends = np.append(ends, self.n_steps)
        return np.concatenate([[0], ends]).astype(np.int64)

    def episodes(self) -> EpisodeSet:
        offsets = self.episode_offsets()
        n = len(offsets) - 1
        return EpisodeSet(obs=self.observations, act=self.actions, reward=self.rewards, offsets=offsets,
                          source_policy=np.array([f"d4rl:{self.path.name}"] * n), source_seed=np.full(n, -1, np.int64))


def is_d4rl_file(path: Path) -> bool:
    try:
        with h5py.File(path, "r") as f:
            return all(isinstance(f.get(k), h5py.Dataset) for k in REQUIRED)
    except OSError:
        return False


def read_d4rl(path: str | os.PathLike) -> D4RLData:
    """Read a D4RL-format file; every problem is a PrefDataError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise PrefDataError(f"{path}: no such file")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise PrefDataError(f"{path}: not a readable HDF5 file: {e}") from None
    with f:
        links = link_problems(f)
        if links:
            raise PrefDataError(f"{path}: {links[0]}")
        check_sizes(f, path)
        missing = [k for k in REQUIRED if not isinstance(f.get(k), h5py.Dataset)]
        if missing:
            raise PrefDataError(f"{path}: not a D4RL-format file (missing {', '.join(missing)}; "
                                f"expected {', '.join(REQUIRED)}, timeouts)")
        obs = f["observations"][()]
        act = f["actions"][()]
        reward = f["rewards"][()]
        terminals = f["terminals"][()]
        timeouts = f["timeouts"][()] if isinstance(f.get("timeouts"), h5py.Dataset) else None
    n = len(obs)
    columns = {"rewards": reward, "terminals": terminals} | ({} if timeouts is None else {"timeouts": timeouts})
    for name, value in columns.items():
        if value.ndim == 2 and value.shape[1] == 1:
            columns[name] = value[:, 0]
        elif value.ndim != 1:
            raise PrefDataError(f"{path}: {name} must be (N,) or (N, 1), got {value.shape}")
        if len(columns[name]) != n:
            raise PrefDataError(f"{path}: {name} has {len(columns[name])} steps, observations {n}")
    if obs.ndim != 2 or act.ndim != 2 or len(act) != n:
        raise PrefDataError(f"{path}: observations must be (N, d) and actions (N, a); got {obs.shape}, {act.shape}")
    if n < 2:
        raise PrefDataError(f"{path}: needs at least 2 steps, has {n}")
    return D4RLData(path=path, observations=obs.astype(np.float32), actions=act.astype(np.float32),
                    rewards=columns["rewards"].astype(np.float32), terminals=columns["terminals"].astype(bool),
                    timeouts=None if timeouts is None else columns["timeouts"].astype(bool))


def qlearning_indices(data: D4RLData, max_episode_steps: int | None = None) -> np.ndarray:
    """Raw step index of every entry of ``d4rl.qlearning_dataset(env, dataset)`` (default
    ``terminate_on_end=False``): (M,) int64, increasing.

    With ``timeouts`` it keeps steps i < N - 1 whose timeout flag is clear. Without them d4rl
    counts steps and drops the one where the counter reaches ``max_episode_steps - 1``; that
    counter restarts at 0 after a dropped step but at 1 after a terminal step, as in d4rl.
    """
    n = data.n_steps
    if data.timeouts is not None:
        return np.flatnonzero(~data.timeouts[: n - 1]).astype(np.int64)
    if max_episode_steps is None:
        raise PrefDataError(f"{data.path}: the file has no timeouts; pass --max-episode-steps (the env's "
                            "step limit) so the qlearning_dataset view can be rebuilt")
    keep = []
    step = 0
    for i in range(n - 1):
        if step == max_episode_steps - 1:
            step = 0
            continue
        if data.terminals[i]:
            step = 0
        keep.append(i)
        step += 1
    return np.asarray(keep, dtype=np.int64)


class D4RLStorage(Storage):
    """``prefdata import d4rl FILE``: the file's episodes as a pool (no pairs) plus held-out episodes;
    label them with ``prefdata generate --source d4rl:FILE``."""

    name = "d4rl"
    summary = "D4RL-format hdf5 (observations, actions, rewards, terminals, timeouts): episodes only"

    @classmethod
    def detect(cls, path: Path) -> bool:
        return path.is_file() and is_d4rl_file(path)

    def read(self, sources: Sequence[str], config: ImportConfig) -> Imported:
        data = read_d4rl(one_source(sources, self.name))
        return episodes_only(data.episodes(), data.path.stem, self.name, sources, config)


def episodes_only(episodes: EpisodeSet, env: str, fmt: str, sources: Sequence[str], config: ImportConfig,
                  **extra) -> Imported:
    """An offline dataset without labels: its episodes become the pool, a fraction the held-out set."""
    heldout_idx = choose_heldout(np.zeros(episodes.n_episodes, bool), config.heldout_fraction, config.seed)
    pool, heldout, _ = split_heldout(episodes, heldout_idx)
    longest = int(pool.lengths.max())
    if config.query_length is not None and config.query_length > longest:
        raise PrefDataError(f"--query-length {config.query_length} is longer than the longest pool episode of "
                            f"{', '.join(map(str, sources))} ({longest} steps); give at most {longest}")
    H = min(config.query_length or 50, longest)
    empty = np.zeros(0, np.int64)
    pairs = PairTable(seg=np.zeros((0, 2)), label=np.zeros((0, 2)), oracle_label=np.zeros((0, 2)),
                      corrupted=np.zeros(0, bool), annotator=np.zeros(0, np.int32))
    attrs = imported_attrs(fmt, env, H, longest, [], sources, config, has_true_reward=True,
                           heldout_fraction=config.heldout_fraction, **extra)
    attrs.update(teacher="none", n_queries=0)
    return Imported(pool=pool, heldout=heldout, seg_episode=empty, seg_start=empty, pairs=pairs, attrs=attrs)
