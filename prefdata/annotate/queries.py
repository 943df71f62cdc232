"""Queries for people: pairs of segments stored without labels, and the oracle's view of them.

``prefdata pairs`` samples queries as ``prefdata generate`` does (same seed streams, same segments
for the same seed) and stores them in /queries/seg. With a simulated teacher the teacher's labels
of the same queries are kept in /pairs beside them, for comparison with the people's; with
``--teacher none`` /pairs is empty. Any dataset of our format can be annotated: without /queries
its queries are its segment pairs (``relabel.query_segments``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from prefdata.atomic import check_writable
from prefdata.errors import PrefDataError
from prefdata.format import PairTable, PreferenceDataset, write_dataset
from prefdata.generate import annotator_attrs, label_segments, sample_segments, stream_seeds, teacher_name
from prefdata.relabel import query_segments
from prefdata.sources import EpisodeSource
from prefdata.teachers import Annotator


@dataclass
class PairsConfig:
    """Everything that defines a dataset of queries for people."""

    n_pairs: int = 100
    """Number of queries (pairs of segments) to show."""
    annotators: Sequence[Annotator] = field(default_factory=list)
    """Simulated teacher(s) whose labels are stored beside the queries; empty for none."""
    crowd_mode: str = "split"
    """With several simulated annotators: 'split' or 'all', as in ``prefdata generate``."""
    segment_length: int | None = None
    """Steps per segment; default from the env (50 DMControl, 25 Meta-world)."""
    n_pool_episodes: int = 20
    """Episodes the segment pool is cut from."""
    n_heldout: int = 100
    """Full held-out episodes for evaluating rewards learnt from the answers."""
    seed: int = 0
    """Master seed; the same seed gives the same queries as ``prefdata generate``."""
    command: str = ""
    """The command line recorded in the file."""

    def __post_init__(self) -> None:
        if self.n_pairs < 1:
            raise PrefDataError(f"n must be >= 1, got {self.n_pairs}")
        if self.n_pool_episodes < 1:
            raise PrefDataError(f"pool episodes must be >= 1, got {self.n_pool_episodes}")
        if self.n_heldout < 0:
            raise PrefDataError(f"held-out episodes must be >= 0, got {self.n_heldout}")
        if self.segment_length is not None and self.segment_length < 1:
            raise PrefDataError(f"segment length must be >= 1, got {self.segment_length}")


def empty_table() -> PairTable:
    return PairTable(seg=np.zeros((0, 2), np.int64), label=np.zeros((0, 2), np.float32),
                     oracle_label=np.zeros((0, 2), np.float32), corrupted=np.zeros(0, bool),
                     annotator=np.zeros(0, np.int32))


def make_pairs(source: EpisodeSource, config: PairsConfig, out: str | os.PathLike, force: bool = False,
               progress: bool = False) -> Path:
    """Collect episodes, sample ``config.n_pairs`` queries, optionally label them with the simulated
    teacher(s), and write a dataset with /queries."""
    out = check_writable(out, force)
    H = config.segment_length or source.default_segment_length
    s_pool, s_heldout, s_pairs, s_teacher = stream_seeds(config.seed)
    pool = source.episodes(config.n_pool_episodes, s_pool, "pool", progress=progress)
    heldout = source.episodes(config.n_heldout, s_heldout, "heldout", progress=progress) if config.n_heldout else None
    if H > source.episode_length:
        raise PrefDataError(f"segment length {H} is longer than the episodes ({source.episode_length} steps)")
    seg_episode, seg_start = sample_segments(pool, 2 * config.n_pairs, H, np.random.default_rng(s_pairs))
    mean_return = float(pool.returns().mean())
    if config.annotators:
        table, crowd, _ = label_segments(pool, seg_episode, seg_start, H, config.annotators, source.episode_length,
                                         np.random.default_rng(s_teacher), config.crowd_mode, mean_return)
        teacher, annotators, n_skipped = teacher_name(config.annotators), annotator_attrs(config.annotators, crowd), crowd.n_skipped
    else:
        table, teacher, annotators, n_skipped = empty_table(), "none", [], 0
    attrs = {
        "env": source.name, "env_id": source.env_id, "domain": source.domain,
        "obs_keys": list(source.obs_keys), "segment_length": H, "episode_length": source.episode_length,
        "teacher": teacher, "annotators": annotators, "crowd_mode": config.crowd_mode,
        "n_queries": config.n_pairs, "n_skipped": n_skipped,
        "mean_return": mean_return, "mean_return_source": "mean true return of the pool's episodes",
        "seed": config.seed,
        "seeds": {"pool": s_pool, "heldout": s_heldout, "pairs": s_pairs, "teacher": s_teacher},
        "query_selection": "uniform", "queries_for": "human annotation (prefdata annotate)",
        "source": source.describe(),
        "command": config.command or "prefdata.annotate.queries.make_pairs (Python API)",
    }
    queries = np.arange(2 * config.n_pairs, dtype=np.int64).reshape(-1, 2)
    return write_dataset(out, pool, heldout, seg_episode, seg_start, table, attrs, force=force, queries=queries)


def dataset_queries(ds: PreferenceDataset) -> np.ndarray:
    """The queries to show: /queries/seg where stored, else the dataset's segment pairs. -> (Q, 2) int64."""
    stored = ds.queries
    return stored if stored is not None else query_segments(ds)


def oracle_answers(ds: PreferenceDataset, queries: np.ndarray) -> np.ndarray:
    """The perfectly rational answer to each query from the true rewards: 0 = left (first segment)
    better, 1 = right; ties give the first, as the simulated oracle. queries: (Q, 2) -> (Q,) int8."""
    if len(queries) == 0:
        return np.zeros(0, np.int8)
    returns = ds.pool.reward[ds.segment_steps(queries)].astype(np.float64).sum(axis=-1)
    return (returns[:, 0] < returns[:, 1]).astype(np.int8)
