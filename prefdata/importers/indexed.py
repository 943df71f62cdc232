"""Label files that give segments as start indices into a D4RL dataset (Preference Transformer,
Uni-RLHF), turned into our pool, segments and pairs.

The indices point into the ``qlearning_dataset`` view (timeout steps dropped), and a segment is
``view[start : start + L]``. The pool is the file's raw episodes (timeout steps included); a
segment is stored as (raw episode, offset) when its L view steps are L consecutive raw steps of
one episode. A segment that crosses an episode boundary of the view (possible: the projects
slice the concatenated array) is kept with exactly the steps the project used, as an extra pool
episode of its own (``source_policy`` "crossing:<start>"); ``n_crossing_segments`` counts them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.episodes import EpisodeSet
from prefdata.format import PairTable
from prefdata.importers.d4rl import D4RLData, qlearning_indices
from prefdata.importers.interface import (
    ImportConfig,
    Imported,
    choose_heldout,
    human_annotator,
    imported_attrs,
    oracle_and_corrupted,
    split_heldout,
)


@dataclass
class LabelGroup:
    """One set of labelled queries: start1, start2 (N,) int64 view indices read from
    ``index_files``; label (N, 2) float32; ``files`` all files of the set, for messages."""

    name: str
    kind: str
    files: list[str]
    index_files: tuple[str, str]
    start1: np.ndarray
    start2: np.ndarray
    label: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.label)
        if not (len(self.start1) == len(self.start2) == n):
            raise PrefDataError(f"{', '.join(self.files)}: {n} labels but {len(self.start1)} and "
                                f"{len(self.start2)} start indices; the label and index files disagree")


def check_query_length(fmt: str, from_names: int | None, option: int | None, default: int | None,
                       files: Sequence[str]) -> int:
    """The query length: the option, checked against what the file names say."""
    if option is not None and from_names is not None and option != from_names:
        raise PrefDataError(f"{fmt}: query length {option} given, but the file names say {from_names} "
                            f"({files[0]})")
    length = option or from_names or default
    if length is None:
        raise PrefDataError(f"{fmt}: the file names do not give the query length; pass --query-length")
    return int(length)


def import_indexed(fmt: str, data: D4RLData, groups: Sequence[LabelGroup], H: int, sources: Sequence[str],
                   config: ImportConfig) -> Imported:
    """Build the dataset: pool = raw episodes (+ crossing segments), one annotator per group."""
    view = qlearning_indices(data, config.max_episode_steps)
    _check_starts(groups, H, len(view), data)
    starts = [np.concatenate([g.start1, g.start2]) for g in groups]
    unique_starts, inverse = np.unique(np.concatenate(starts), return_inverse=True)
    raw = view[unique_starts[:, None] + np.arange(H)]  # (U, H) raw steps of every distinct segment
    episodes = data.episodes()
    episode_of = np.searchsorted(episodes.offsets, raw, side="right") - 1
    inside = (raw[:, -1] - raw[:, 0] == H - 1) & (episode_of[:, 0] == episode_of[:, -1])

    touched = np.zeros(episodes.n_episodes, bool)
    touched[np.unique(episode_of)] = True
    heldout_idx = choose_heldout(touched, config.heldout_fraction, config.seed)
    pool, heldout, new_index = split_heldout(episodes, heldout_idx)
    crossing = np.flatnonzero(~inside)
    first_fragment = pool.n_episodes
    if len(crossing):
        pool = _append_fragments(pool, data, raw[crossing], unique_starts[crossing])
    seg_episode = np.empty(len(unique_starts), np.int64)
    seg_start = np.zeros(len(unique_starts), np.int64)
    seg_episode[inside] = new_index[episode_of[inside, 0]]
    seg_start[inside] = raw[inside, 0] - episodes.offsets[episode_of[inside, 0]]
    seg_episode[crossing] = first_fragment + np.arange(len(crossing))

    table, annotators = _pairs(groups, inverse, data.rewards[raw])
    attrs = imported_attrs(
        fmt, data.path.stem, H, int(episodes.lengths.max()), annotators, sources, config, has_true_reward=True,
        n_queries=len(table), n_crossing_segments=int(len(crossing)), heldout_fraction=config.heldout_fraction,
        d4rl_dataset=str(data.path), qlearning_view_steps=int(len(view)),
        label_mapping="0: first preferred, 1: second, -1: equal (0.5, 0.5); scripted float rows kept as given")
    return Imported(pool=pool, heldout=heldout, seg_episode=seg_episode, seg_start=seg_start, pairs=table,
                    attrs=attrs)


def _check_starts(groups: Sequence[LabelGroup], H: int, view_steps: int, data: D4RLData) -> None:
    """Every label file's start indices inside the qlearning_dataset view, a whole query after each."""
    for g in groups:
        for s, name in zip((g.start1, g.start2), g.index_files):
            if len(s) and s.min() < 0:
                raise PrefDataError(f"{name}: negative start index {int(s.min())}")
            if len(s) and s.max() + H > view_steps:
                raise PrefDataError(
                    f"{name}: start indices reach {int(s.max())} + query length {H} = {int(s.max()) + H}, past "
                    f"the {view_steps} steps of the qlearning_dataset view of {data.path} ({data.n_steps} raw "
                    "steps); is this the dataset the labels were made for?")


def _pairs(groups: Sequence[LabelGroup], inverse: np.ndarray, segment_rewards: np.ndarray) -> tuple[PairTable, list]:
    """The pairs as segment indices of each group's (first, second) starts, groups one after another,
    with their oracle labels; and one annotator per group. segment_rewards: (U, H) true rewards of
    every distinct segment."""
    seg = np.empty((0, 2), np.int64)
    label, annotator, annotators = [], [], []
    at = 0
    for k, g in enumerate(groups):
        n = len(g.label)
        idx = inverse[at: at + 2 * n]
        at += 2 * n
        seg = np.concatenate([seg, np.stack([idx[:n], idx[n:]], axis=1)])
        label.append(g.label)
        annotator.append(np.full(n, k, np.int32))
        annotators.append(human_annotator(k, g.name, g.kind, ", ".join(g.files)))
    labels = np.concatenate(label)
    rewards = segment_rewards[seg]  # (N, 2, H)
    oracle, corrupted = oracle_and_corrupted(labels, rewards[:, 0], rewards[:, 1])
    table = PairTable(seg=seg, label=labels, oracle_label=oracle, corrupted=corrupted,
                      annotator=np.concatenate(annotator))
    return table, annotators


def _append_fragments(pool: EpisodeSet, data: D4RLData, raw: np.ndarray, starts: np.ndarray) -> EpisodeSet:
    """Add segments that cross episode boundaries as episodes of their own. raw: (C, H) raw steps."""
    H = raw.shape[1]
    flat = raw.reshape(-1)
    return EpisodeSet(
        obs=np.concatenate([pool.obs, data.observations[flat]]),
        act=np.concatenate([pool.act, data.actions[flat]]),
        reward=np.concatenate([pool.reward, data.rewards[flat]]),
        offsets=np.concatenate([pool.offsets, pool.offsets[-1] + H * np.arange(1, len(raw) + 1)]),
        source_policy=np.concatenate([pool.source_policy, [f"crossing:{int(s)}" for s in starts]]),
        source_seed=np.concatenate([pool.source_seed, np.full(len(raw), -1, np.int64)]))


def split_sources(sources: Sequence[str], fmt: str) -> tuple[str, list[Path]]:
    """Separate the one D4RL HDF5 file from the label files and folders among ``sources``."""
    hdf5: list[Path] = []
    labels: list[Path] = []
    for s in sources:
        path = Path(s)
        if not path.exists():
            raise PrefDataError(f"{path}: no such file or folder")
        (hdf5 if path.is_file() and h5py.is_hdf5(path) else labels).append(path)
    if len(hdf5) != 1:
        raise PrefDataError(f"{fmt}: give the label files (or their folder) and exactly one D4RL-format .hdf5 "
                            f"dataset they index into; got {len(hdf5)} HDF5 files")
    if not labels:
        raise PrefDataError(f"{fmt}: no label files given, only the dataset {hdf5[0]}")
    return str(hdf5[0]), labels
