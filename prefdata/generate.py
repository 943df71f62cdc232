"""From episodes to a labelled dataset: cut segment pairs from a pool, label them, write the file.

Random streams (one SeedSequence per seed, spawned in this fixed order): pool episodes, held-out
episodes, segment sampling, teacher draws. Each stage is therefore reproducible on its own.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from prefdata.common.atomic import check_writable
from prefdata.common.errors import PrefDataError
from prefdata.episodes import EpisodeSet
from prefdata.features import visible_feature
from prefdata.format import PairTable, write_dataset
from prefdata.queries import choose_segments, sample_segments
from prefdata.reward_model import load_reward_model
from prefdata.sources import EpisodeSource
from prefdata.teachers import Annotator, CrowdLabels, PairSums, crowd_gammas, label_crowd_sums, needs_feature, pair_sums


@dataclass
class GenerateConfig:
    """Everything that defines a generated dataset."""

    needs_teacher: ClassVar[bool] = True

    n_pairs: int = 1000
    """Number of queries to label (skipped ones are counted, not stored)."""
    annotators: Sequence[Annotator] = field(default_factory=list)
    """The teacher(s). One annotator is the ordinary case; several form a crowd."""
    crowd_mode: str = "split"
    """With several annotators: 'split' (each pair to one annotator) or 'all' (every annotator labels every pair)."""
    segment_length: int | None = None
    """Steps per segment (default: 50 DMControl, 25 Meta-world, 25 synthetic)."""
    n_pool_episodes: int | None = None
    """Episodes the segment pool is cut from (default: about 100k steps: 100 DMControl, 200 Meta-world; 20 synthetic)."""
    n_heldout: int = 100
    """Full held-out episodes for evaluation; no pair touches them."""
    seed: int = 0
    """Master seed: every stage's random stream (rollouts, queries, labels) derives from it."""
    query: str = "uniform"
    """Query selection: uniform, or disagreement / entropy over candidates scored by --reward-run."""
    reward_run: str | None = None
    """Reward-model run folder that scores the candidates of --query disagreement / entropy."""
    candidates_factor: int = 10
    """Disagreement / entropy queries pick N among this many times N uniform candidates (PEBBLE: 10)."""
    command: str = ""
    """The command line recorded in the file."""

    def __post_init__(self) -> None:
        if self.n_pairs < 1:
            raise PrefDataError(f"n must be >= 1, got {self.n_pairs}")
        if self.n_pool_episodes is not None and self.n_pool_episodes < 1:
            raise PrefDataError(f"pool episodes must be >= 1, got {self.n_pool_episodes}")
        if self.n_heldout < 0:
            raise PrefDataError(f"held-out episodes must be >= 0, got {self.n_heldout}")
        if self.segment_length is not None and self.segment_length < 1:
            raise PrefDataError(f"segment length must be >= 1, got {self.segment_length}")
        if self.needs_teacher and not self.annotators:
            raise PrefDataError("need a teacher")
        if self.query != "uniform" and not self.reward_run:
            raise PrefDataError(f"query selection {self.query!r} needs a reward model: pass --reward-run RUN")


def stream_seeds(seed: int, n: int = 4) -> list[int]:
    """Independent integer seeds for the stages, derived from one master seed."""
    if seed < 0:
        raise PrefDataError(f"seed must be >= 0, got {seed}")
    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(n)]


_CHUNK = 1 << 16
"""Pairs handled at once. A myopic teacher's discounted sums are BLAS dot products
whose last bit can depend on a row's place in the call (and, before chunking, on the thread count);
undiscounted sums (gamma = 1, every preset but myopic) are the same bits in any chunking."""


def segment_sums(pool: EpisodeSet, seg_episode: np.ndarray, seg_start: np.ndarray, H: int, gammas: Sequence[float],
                 obs_keys: Sequence[str] | None = None) -> PairSums:
    """The teacher's sums of the pairs of segments (2i, 2i + 1), gathered ``_CHUNK`` pairs at a time:
    memory is a few arrays of N floats, not the (N, 2, H) rewards. ``obs_keys``: also sum the visible
    feature (for a biased teacher)."""
    n = len(seg_episode) // 2
    R0, R1 = np.empty(n), np.empty(n)
    D = {g: (np.empty(n), np.empty(n)) for g in gammas}
    F = (np.empty(n), np.empty(n)) if obs_keys is not None else None
    for a in range(0, n, _CHUNK):
        b = min(n, a + _CHUNK)
        steps = pool.segment_steps(seg_episode[2 * a:2 * b], seg_start[2 * a:2 * b], H)
        rewards = pool.reward[steps].reshape(-1, 2, H)
        features = None
        if obs_keys is not None:
            per_step = visible_feature(obs_keys, pool.obs[steps.reshape(-1)]).reshape(-1, 2, H)
            features = (per_step[:, 0], per_step[:, 1])
        part = pair_sums(rewards[:, 0], rewards[:, 1], gammas, features)
        R0[a:b], R1[a:b] = part.R0, part.R1
        for g, (d0, d1) in part.D.items():
            D[g][0][a:b], D[g][1][a:b] = d0, d1
        if F is not None and part.F is not None:
            F[0][a:b], F[1][a:b] = part.F
    return PairSums(H, R0, R1, D, F)


def label_segments(pool: EpisodeSet, seg_episode: np.ndarray, seg_start: np.ndarray, H: int,
                   annotators: Sequence[Annotator], episode_length: int, rng: np.random.Generator,
                   crowd_mode: str = "split", mean_return: float | None = None,
                   obs_keys: Sequence[str] | None = None) -> tuple[PairTable, CrowdLabels, float]:
    """Label pairs of segments (2i, 2i + 1). Thresholds use ``mean_return`` (default: the pool's
    mean episode return); ``obs_keys`` name the observations, for a ``biased`` annotator's feature.
    Returns the pair table, the raw crowd labels and the mean return used."""
    if mean_return is None:
        mean_return = float(pool.returns().mean())
    biased = any(needs_feature(a.params) for a in annotators)
    if biased and obs_keys is None:
        raise PrefDataError("teacher: the biased teacher needs the observation keys of the pool")
    sums = segment_sums(pool, seg_episode, seg_start, H, crowd_gammas(annotators), obs_keys if biased else None)
    crowd = label_crowd_sums(sums, annotators, mean_return, episode_length, rng, crowd_mode)
    del sums
    seg = np.stack([2 * crowd.pair, 2 * crowd.pair + 1], axis=1)
    table = PairTable(seg=seg, label=crowd.label, oracle_label=crowd.oracle_label,
                      corrupted=crowd.corrupted, annotator=crowd.annotator)
    return table, crowd, mean_return


def annotator_attrs(annotators: Sequence[Annotator], crowd: CrowdLabels) -> list[dict]:
    return [{"id": k, "name": a.name, "params": a.params.to_dict(), "thresholds": th.to_dict()}
            for k, (a, th) in enumerate(zip(annotators, crowd.thresholds))]


def teacher_name(annotators: Sequence[Annotator]) -> str:
    return annotators[0].name if len(annotators) == 1 else "crowd(" + ";".join(a.name for a in annotators) + ")"


@dataclass
class SampledQueries:
    """The collected episodes and the sampled queries (segments 2i, 2i + 1) before any label.

    seg_episode, seg_start: (2N,) int64; seeds: the per-stage seeds; selection: how queries were chosen.
    """

    pool: EpisodeSet
    heldout: EpisodeSet | None
    segment_length: int
    seg_episode: np.ndarray
    seg_start: np.ndarray
    seeds: dict
    selection: dict


def sample_queries(source: EpisodeSource, config: GenerateConfig, progress: bool = False) -> SampledQueries:
    """Collect the pool and held-out episodes from ``source`` and sample ``config.n_pairs`` queries."""
    H = config.segment_length or source.default_segment_length
    model = None
    if config.query != "uniform" and config.reward_run is not None:  # __post_init__: never None here
        model = load_reward_model(config.reward_run)
    s_pool, s_heldout, s_pairs, s_teacher = stream_seeds(config.seed)
    n_pool = config.n_pool_episodes or getattr(source, "default_pool_episodes", None) or 20
    pool = source.episodes(n_pool, s_pool, "pool", progress=progress)
    heldout = source.episodes(config.n_heldout, s_heldout, "heldout", progress=progress) if config.n_heldout else None
    if H > source.episode_length:
        raise PrefDataError(f"segment length {H} is longer than the episodes ({source.episode_length} steps)")
    selection = {"method": "uniform"}
    if model is None:
        seg_episode, seg_start = sample_segments(pool, 2 * config.n_pairs, H, np.random.default_rng(s_pairs))
    else:
        seg_episode, seg_start, selection = choose_segments(pool, config.n_pairs, H, np.random.default_rng(s_pairs),
                                                            config.query, model, config.candidates_factor)
        selection["reward_run"] = str(config.reward_run)
    seeds = {"pool": s_pool, "heldout": s_heldout, "pairs": s_pairs, "teacher": s_teacher}
    return SampledQueries(pool, heldout, H, seg_episode, seg_start, seeds, selection)


def dataset_attrs(source: EpisodeSource, config: GenerateConfig, sampled: SampledQueries, teacher: str,
                  annotators: list[dict], n_skipped: int, mean_return: float, command_default: str) -> dict:
    """The attributes every generated dataset carries (see docs/format.md)."""
    return {
        "env": source.name, "env_id": source.env_id, "domain": source.domain,
        "obs_keys": list(source.obs_keys), "segment_length": sampled.segment_length,
        "episode_length": source.episode_length,
        "teacher": teacher, "annotators": annotators,
        "crowd_mode": config.crowd_mode, "n_queries": config.n_pairs, "n_skipped": n_skipped,
        "mean_return": mean_return, "mean_return_source": "mean true return of the pool's episodes",
        "seed": config.seed, "seeds": sampled.seeds,
        "query_selection": config.query, "query_selection_details": sampled.selection, "source": source.describe(),
        "command": config.command or command_default,
    }


def generate(source: EpisodeSource, config: GenerateConfig, out: str | os.PathLike, force: bool = False,
             progress: bool = False) -> Path:
    """Collect episodes from ``source``, cut and label ``config.n_pairs`` pairs, write ``out``."""
    out = check_writable(out, force)
    q = sample_queries(source, config, progress)
    table, crowd, mean_return = label_segments(q.pool, q.seg_episode, q.seg_start, q.segment_length,
                                               config.annotators, source.episode_length,
                                               np.random.default_rng(q.seeds["teacher"]), config.crowd_mode,
                                               obs_keys=source.obs_keys)
    attrs = dataset_attrs(source, config, q, teacher_name(config.annotators),
                          annotator_attrs(config.annotators, crowd), crowd.n_skipped, mean_return,
                          "prefdata.generate.generate (Python API)")
    return write_dataset(out, q.pool, q.heldout, q.seg_episode, q.seg_start, table, attrs, force=force)
