"""Queries for people: pairs of segments stored without labels, and the oracle's view of them.

``prefdata pairs`` samples queries as ``prefdata generate`` does (same seed streams, same segments
for the same seed) and stores them in /queries/seg. With a simulated teacher the teacher's labels
of the same queries are kept in /pairs beside them, for comparison with the people's; with
``--teacher none`` /pairs is empty. Any dataset of our format can be annotated: without /queries
its queries are its segment pairs (``relabel.query_segments``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from prefdata.common.atomic import check_writable
from prefdata.format import PairTable, PreferenceDataset, write_dataset
from prefdata.generate import GenerateConfig, annotator_attrs, dataset_attrs, label_segments, sample_queries, teacher_name
from prefdata.relabel import query_segments
from prefdata.sources import EpisodeSource


@dataclass
class PairsConfig(GenerateConfig):
    """``GenerateConfig`` for queries shown to people: the simulated teacher is optional (its labels
    are stored beside the queries for comparison), and the same seed gives the same queries as
    ``prefdata generate``."""

    needs_teacher: ClassVar[bool] = False
    n_pairs: int = 100
    """Number of queries (pairs of segments) to show."""
    n_pool_episodes: int | None = 20
    """Episodes the segment pool is cut from."""


def empty_table() -> PairTable:
    return PairTable(seg=np.zeros((0, 2), np.int64), label=np.zeros((0, 2), np.float32),
                     oracle_label=np.zeros((0, 2), np.float32), corrupted=np.zeros(0, bool),
                     annotator=np.zeros(0, np.int32))


def make_pairs(source: EpisodeSource, config: PairsConfig, out: str | os.PathLike, force: bool = False,
               progress: bool = False) -> Path:
    """Collect episodes, sample ``config.n_pairs`` queries, optionally label them with the simulated
    teacher(s), and write a dataset with /queries."""
    out = check_writable(out, force)
    q = sample_queries(source, config, progress)
    mean_return = float(q.pool.returns().mean())
    if config.annotators:
        table, crowd, _ = label_segments(q.pool, q.seg_episode, q.seg_start, q.segment_length, config.annotators,
                                         source.episode_length, np.random.default_rng(q.seeds["teacher"]),
                                         config.crowd_mode, mean_return, obs_keys=source.obs_keys)
        teacher, annotators, n_skipped = teacher_name(config.annotators), annotator_attrs(config.annotators, crowd), crowd.n_skipped
    else:
        table, teacher, annotators, n_skipped = empty_table(), "none", [], 0
    attrs = dataset_attrs(source, config, q, teacher, annotators, n_skipped, mean_return,
                          "prefdata.annotate.queries.make_pairs (Python API)")
    attrs["queries_for"] = "human annotation (prefdata annotate)"
    queries = np.arange(2 * config.n_pairs, dtype=np.int64).reshape(-1, 2)
    return write_dataset(out, q.pool, q.heldout, q.seg_episode, q.seg_start, table, attrs, force=force,
                         queries=queries)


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
