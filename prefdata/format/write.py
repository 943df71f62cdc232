"""Writing a dataset: ``write_dataset`` refuses parts that do not fit together, then writes the whole
file atomically. The same parts give the same bytes: no timestamps, attributes in sorted order (then
the arrays' checksums, ``prefdata.format.digest``), chunks of a fixed number of rows."""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from prefdata.common.atomic import atomic_path, write_bytes
from prefdata.common.version import __version__
from prefdata.episodes import EpisodeSet
from prefdata.format import digest
from prefdata.format.checks import check_parts
from prefdata.format.pairs import PairTable
from prefdata.format.schema import FORMAT_NAME, SCHEMA_VERSION, encode_attr

_CHUNK_ROWS = 4096
_STR = h5py.string_dtype("utf-8")


def _dataset(group: h5py.Group, name: str, data: np.ndarray, compress: bool = True) -> None:
    data = np.asarray(data)
    kwargs: dict = {"track_times": False}
    if compress and data.size:
        rows = max(1, min(len(data), _CHUNK_ROWS))
        kwargs.update(chunks=(rows,) + data.shape[1:], compression="gzip", compression_opts=4, shuffle=True)
    group.create_dataset(name, data=data, **kwargs)


def write_episode_store(group: h5py.Group, episodes: EpisodeSet) -> None:
    _dataset(group, "obs", episodes.obs)
    _dataset(group, "act", episodes.act)
    _dataset(group, "reward", episodes.reward)
    _dataset(group, "offsets", episodes.offsets, compress=False)
    group.create_dataset("source_policy", data=np.asarray(episodes.source_policy, dtype=object),
                         dtype=_STR, track_times=False)
    _dataset(group, "source_seed", episodes.source_seed, compress=False)
    if episodes.success is not None:
        _dataset(group, "success", episodes.success)
    if episodes.physics is not None:
        _dataset(group, "physics", episodes.physics)
        group.attrs["physics_layout"] = json.dumps(episodes.physics_layout, sort_keys=True)


def write_dataset(path: str | os.PathLike, pool: EpisodeSet, heldout: EpisodeSet | None,
                  seg_episode: np.ndarray, seg_start: np.ndarray, pairs: PairTable, attrs: dict,
                  force: bool = False, queries: np.ndarray | None = None) -> Path:
    """Write a whole dataset atomically. ``attrs`` must hold at least segment_length, env,
    episode_length, teacher and annotators; schema and package versions are added here.
    ``queries``: optional (Q, 2) segment indices of queries for people, stored as /queries/seg."""
    seg_episode = np.asarray(seg_episode, dtype=np.int64)
    seg_start = np.asarray(seg_start, dtype=np.int64)
    if queries is not None:
        queries = np.asarray(queries, dtype=np.int64)
    check_parts(pool, heldout, seg_episode, seg_start, pairs.seg, queries, int(attrs["segment_length"]))
    full = {
        "format": FORMAT_NAME, "schema_version": SCHEMA_VERSION, "package_version": __version__,
        "obs_dim": pool.obs_dim, "act_dim": pool.act_dim, "n_pairs": len(pairs),
        "n_segments": len(seg_episode), "n_pool_episodes": pool.n_episodes,
        "n_heldout_episodes": 0 if heldout is None else heldout.n_episodes,
        **attrs,
    }
    full.pop(digest.ATTR, None)  # a relabelled file's attributes: its checksums are written anew, last
    def fill(f: h5py.File) -> None:
        for key in sorted(full):
            f.attrs[key] = encode_attr(full[key])
        write_episode_store(f.create_group("pool"), pool)
        if heldout is not None:
            write_episode_store(f.create_group("heldout"), heldout)
        g = f.create_group("segments")
        _dataset(g, "episode", seg_episode)
        _dataset(g, "start", seg_start)
        _write_pairs(f.create_group("pairs"), pairs)
        if queries is not None:
            _dataset(f.create_group("queries"), "seg", queries)
        digest.store(f)

    with atomic_path(path, force=force) as tmp:
        write_image(tmp, fill)
    return Path(path)


def write_image(tmp: Path, fill) -> None:
    """Build the HDF5 file in memory (the core driver, no backing store), then write its bytes to
    ``tmp`` with plain writes. HDF5 never writes to the disk itself, so a disk that fills (or a file
    size limit) is one ``OSError`` of the last write, which the caller's ``atomic_path`` turns into a
    removed temporary; HDF5's own write-failure paths ended in a segmentation fault. The file holds
    what a direct write held (groups, arrays, dtypes, chunks, compression, attributes), laid out by
    HDF5 in other bytes (tests/fixtures/quickstart-sha256.json)."""
    with h5py.File(tmp.name, "w", driver="core", backing_store=False, track_order=True) as f:
        fill(f)
        f.flush()
        image = f.id.get_file_image()
    write_bytes(tmp, image, "dataset")


def _write_pairs(group: h5py.Group, pairs: PairTable) -> None:
    _dataset(group, "seg", pairs.seg)
    _dataset(group, "label", pairs.label)
    _dataset(group, "oracle_label", pairs.oracle_label)
    _dataset(group, "corrupted", pairs.corrupted)
    _dataset(group, "annotator", pairs.annotator)
