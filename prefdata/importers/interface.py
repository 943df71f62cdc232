"""The one small interface every foreign format implements, and what the readers share.

A ``Storage`` subclass reads one format into an ``Imported`` (our pool, held-out episodes,
segments and labelled pairs, ready for ``prefdata.format.write_dataset``) and, where the format
can hold our data, writes a dataset back out. ``detect`` lets ``prefdata.load`` recognise a file.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.episodes import EpisodeSet
from prefdata.format import PairTable, PreferenceDataset, write_dataset
from prefdata.teachers import oracle_labels

DEFAULT_HELDOUT_FRACTION = 0.1


READERS = ("auto", "minari", "h5py")
"""The readers of a Minari source (``ImportConfig.reader``)."""


@dataclass
class ImportConfig:
    """Options of ``prefdata import`` (and of ``prefdata.load`` on foreign files)."""

    query_length: int | None = None
    """Segment length of index-based label files (pt, uni-rlhf; default: the length in the file
    names, _q{L} for PT and len_{L} for Uni-RLHF, else 100 for PT; a value other than the file names
    say is an error); for d4rl / minari, the segment length recorded in the file (default 50)."""
    heldout_fraction: float = DEFAULT_HELDOUT_FRACTION
    """Fraction of a D4RL / Minari source's episodes kept whole as /heldout, chosen only among
    episodes that no imported pair touches (fewer when not enough are untouched)."""
    seed: int = 0
    """Seed of the held-out choice."""
    reader: str = "auto"
    """Minari sources: 'minari' (the minari package's reader), 'h5py' (a plain reader of its HDF5
    layout) or 'auto' (minari when installed)."""
    max_episode_steps: int | None = None
    """D4RL files without ``timeouts``: the env's step limit, which d4rl.qlearning_dataset then uses."""
    command: str = ""
    """The command line recorded in the file."""
    progress: bool = False
    """Show progress bars on the slow parts (episode-by-episode reading)."""

    def __post_init__(self) -> None:
        if self.query_length is not None and self.query_length < 1:
            raise PrefDataError(f"query length must be >= 1, got {self.query_length}")
        if not 0.0 <= self.heldout_fraction < 1.0:
            raise PrefDataError(f"held-out fraction must lie in [0, 1), got {self.heldout_fraction}")
        if self.seed < 0:
            raise PrefDataError(f"seed must be >= 0, got {self.seed}")
        if self.reader not in READERS:
            raise PrefDataError(f"reader must be auto, minari or h5py, got {self.reader!r}")
        if self.max_episode_steps is not None and self.max_episode_steps < 1:
            raise PrefDataError(f"max episode steps must be >= 1, got {self.max_episode_steps}")


@dataclass
class Imported:
    """A foreign dataset in our terms. seg_episode, seg_start: (M,) int64 into ``pool``; ``attrs``
    holds everything ``write_dataset`` needs (segment_length, env, episode_length, teacher, ...)."""

    pool: EpisodeSet
    heldout: EpisodeSet | None
    seg_episode: np.ndarray
    seg_start: np.ndarray
    pairs: PairTable
    attrs: dict

    def write(self, out: str | os.PathLike, force: bool = False) -> Path:
        return write_dataset(out, self.pool, self.heldout, self.seg_episode, self.seg_start, self.pairs,
                             self.attrs, force=force)


class Storage(ABC):
    """One foreign format: ``read`` always, ``write`` where the format can hold our data."""

    name: ClassVar[str]
    summary: ClassVar[str]

    @classmethod
    def detect(cls, path: Path) -> bool:
        """Whether ``path`` is a single file or folder of this format that ``read`` opens alone."""
        return False

    @abstractmethod
    def read(self, sources: Sequence[str], config: ImportConfig) -> Imported:
        """Read ``sources`` (paths, or ids where the format has them) into our terms."""

    def write(self, ds: PreferenceDataset, out: str, force: bool = False, progress: bool = False) -> str:
        raise PrefDataError(f"export to {self.name} is not supported; export formats are ipl and minari")


# ------------------------------------------------------------------------------- shared pieces

def labels_from_ints(values, what: str) -> np.ndarray:
    """B-Pref / PT / Uni-RLHF integer labels (0 first, 1 second, -1 equal) -> (N, 2) float32."""
    values = np.asarray(values)
    if values.ndim != 1 or values.dtype.kind not in "iub":
        raise PrefDataError(f"{what}: expected a 1-d list of integer labels, got {values.dtype} {values.shape}")
    bad = ~np.isin(values, (-1, 0, 1))
    if bad.any():
        raise PrefDataError(f"{what}: labels must be 0, 1 or -1; found {sorted(set(values[bad].tolist()))[:5]}")
    label = np.zeros((len(values), 2), np.float32)
    label[values == 0, 0] = 1.0
    label[values == 1, 1] = 1.0
    label[values == -1] = 0.5
    return label


def labels_from_p_second(p, what: str) -> np.ndarray:
    """P(second preferred), (N,) in [0, 1] -> (N, 2) float32 distributions."""
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 1:
        raise PrefDataError(f"{what}: labels must be a 1-d array, got shape {p.shape}")
    if not np.all(np.isfinite(p)) or np.any(p < 0) or np.any(p > 1):
        raise PrefDataError(f"{what}: labels must be probabilities in [0, 1]")
    return np.stack([1.0 - p, p], axis=1).astype(np.float32)


def oracle_and_corrupted(label: np.ndarray, r0: np.ndarray, r1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rational label from true rewards and whether a decided label disagrees with it.

    label: (N, 2); r0, r1: (N, H) true rewards. Returns oracle_label (N, 2) float32 and corrupted
    (N,) bool. Labels of exactly 0.5 ("equal") are never counted as corrupted, as for our teachers.
    """
    oracle = oracle_labels(r0, r1)
    decided = label[:, 1] != 0.5
    corrupted = decided & ((label[:, 1] > 0.5) != (oracle[:, 1] > 0.5))
    return oracle, corrupted


def take_episodes(episodes: EpisodeSet, idx: np.ndarray) -> EpisodeSet:
    """The episodes ``idx`` (E',) int of a set, in that order."""
    idx = np.asarray(idx, dtype=np.int64)
    steps = np.concatenate([np.arange(episodes.offsets[e], episodes.offsets[e + 1]) for e in idx])
    return EpisodeSet(
        obs=episodes.obs[steps], act=episodes.act[steps], reward=episodes.reward[steps],
        offsets=np.concatenate([[0], np.cumsum(episodes.lengths[idx])]),
        source_policy=episodes.source_policy[idx], source_seed=episodes.source_seed[idx],
        success=None if episodes.success is None else episodes.success[steps],
        physics=None if episodes.physics is None else episodes.physics[steps],
        physics_layout=episodes.physics_layout)


def choose_heldout(touched: np.ndarray, fraction: float, seed: int) -> np.ndarray:
    """Held-out episodes: round(fraction * E) drawn uniformly (seeded) among the untouched ones,
    all untouched ones if fewer, and never every episode. touched: (E,) bool -> sorted (K,) int64."""
    n_episodes = len(touched)
    want = min(int(round(fraction * n_episodes)), n_episodes - 1)
    free = np.flatnonzero(~np.asarray(touched, dtype=bool))
    if want <= 0 or len(free) == 0:
        return np.zeros(0, np.int64)
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(free, size=min(want, len(free)), replace=False)).astype(np.int64)


def split_heldout(episodes: EpisodeSet, heldout_idx: np.ndarray) -> tuple[EpisodeSet, EpisodeSet | None, np.ndarray]:
    """Split off held-out episodes. Returns pool, heldout (None when empty) and ``new_index``
    (E,) int64: the pool position of each original episode (-1 for held-out ones)."""
    is_heldout = np.zeros(episodes.n_episodes, bool)
    is_heldout[heldout_idx] = True
    keep = np.flatnonzero(~is_heldout)
    new_index = np.full(episodes.n_episodes, -1, np.int64)
    new_index[keep] = np.arange(len(keep))
    if not is_heldout.any():
        return episodes, None, new_index
    return take_episodes(episodes, keep), take_episodes(episodes, np.flatnonzero(is_heldout)), new_index


def segments_as_episodes(obs: np.ndarray, act: np.ndarray, reward: np.ndarray,
                         source_policy: Sequence[str]) -> EpisodeSet:
    """Pairs without episodes: every segment becomes its own pool episode.

    obs: (N, 2, L, obs_dim); act: (N, 2, L, act_dim); reward: (N, 2, L); source_policy: (N,) str,
    each pair's origin. Segment 2i is pair i's first, 2i + 1 its second.
    """
    n, _, L = reward.shape
    return EpisodeSet(obs=obs.reshape(2 * n * L, -1), act=act.reshape(2 * n * L, -1), reward=reward.reshape(-1),
                      offsets=np.arange(0, 2 * n * L + 1, L, dtype=np.int64),
                      source_policy=np.repeat(np.asarray(source_policy, dtype=object), 2),
                      source_seed=np.full(2 * n, -1, np.int64))


def human_annotator(k: int, name: str, kind: str, source: str) -> dict:
    """An ``annotators`` entry for labels that came with a file rather than from our teachers."""
    return {"id": k, "name": name, "params": {"kind": kind, "source": source}, "thresholds": None}


def imported_attrs(fmt: str, env: str, H: int, episode_length: int, annotators: list[dict],
                   sources: Sequence[str], config: ImportConfig, has_true_reward: bool, **extra) -> dict:
    """The attributes every imported dataset carries."""
    return {
        "env": env, "env_id": env, "domain": fmt, "obs_keys": extra.pop("obs_keys", ["observations"]),
        "segment_length": int(H), "episode_length": int(episode_length),
        "teacher": annotators[0]["name"] if len(annotators) == 1 else
        "crowd(" + ";".join(a["name"] for a in annotators) + ")",
        "annotators": annotators, "crowd_mode": "given", "n_skipped": 0, "seed": config.seed,
        "query_selection": "given", "imported_from": fmt, "import_sources": [str(s) for s in sources],
        "has_true_reward": has_true_reward,
        "command": config.command or f"prefdata.importers ({fmt}, Python API)", **extra,
    }


def one_source(sources: Sequence[str], fmt: str) -> str:
    if len(sources) != 1:
        raise PrefDataError(f"{fmt}: give exactly one source, got {len(sources)}")
    return sources[0]
