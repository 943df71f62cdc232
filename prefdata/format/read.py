"""Reading a dataset: ``PreferenceDataset`` opens a file, refuses it on the first problem the checks
find without reading data, and loads each part on first use; ``load``, and ``file_hash``, a file's
identity."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import traceback
from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.common.paths import check_regular_file
from prefdata.episodes import Episode, EpisodeSet
from prefdata.format.checks import link_problems, missing_groups, structure_problems
from prefdata.format.pairs import PairTable
from prefdata.format.schema import FORMAT_NAME, PARTS, SCHEMA_VERSION, decode_attr


def check_dataset_path(path: str | os.PathLike) -> None:
    """Refuse an empty path, a directory, a missing path or one that is not a regular file, before h5py
    opens it."""
    if not str(path):
        raise PrefDataError("no dataset path given (an empty string)")
    path = Path(path)
    if os.path.isdir(path):
        raise PrefDataError(f"{path} is a directory, not a dataset file")
    check_regular_file(path)  # a FIFO would block h5py's open for ever


def from_hdf5(e: BaseException) -> bool:
    """Whether an exception was raised by h5py (a file HDF5 cannot read: damaged metadata, a bad
    B-tree, a heap out of bounds surface as RuntimeError, KeyError, OSError or ValueError)."""
    frames = traceback.extract_tb(e.__traceback__)
    return bool(frames) and "h5py/" in frames[-1].filename.replace("\\", "/")


@contextlib.contextmanager
def damaged_hdf5(path: str | os.PathLike, what: str = "damaged HDF5 file"):
    """Turn an error h5py raises while reading ``path`` into a one-line ``PrefDataError``; every
    other exception passes through (a bug of ours stays a traceback)."""
    try:
        yield
    except PrefDataError:
        raise
    except Exception as e:
        if not from_hdf5(e):
            raise
        raise PrefDataError(f"{path}: {what}, HDF5 cannot read it ({type(e).__name__}: "
                            f"{str(e).strip(chr(39))})") from None


EXPANSION = 1100
"""How many times its own size a file's arrays may claim: deflate, the densest filter HDF5 files use
here, expands at most about 1032-fold."""
FLOOR = 64 << 20
"""Bytes any file's arrays may claim, whatever its size."""


def size_problems(f: h5py.File, path: str | os.PathLike) -> list[str]:
    """Arrays whose shape claims more bytes than the file could hold (``EXPANSION`` times its size,
    at least ``FLOOR``): a damaged dataspace would otherwise make the first read allocate them."""
    bound = max(FLOOR, EXPANSION * os.path.getsize(path))
    problems: list[str] = []

    def visit(name: str, obj) -> None:
        if isinstance(obj, h5py.Dataset) and obj.shape is not None:
            claimed = int(np.prod(obj.shape, dtype=object)) * obj.dtype.itemsize
            if claimed > bound:
                problems.append(f"/{name} claims {claimed:,} bytes ({obj.shape}) in a file of "
                                f"{os.path.getsize(path):,}: its shape is damaged")

    f.visititems(visit)
    return problems


def check_sizes(f: h5py.File, path: str | os.PathLike) -> None:
    """``size_problems``' first, raised (before any array is read)."""
    problems = size_problems(f, path)
    if problems:
        raise PrefDataError(f"{path}: {problems[0]}")


def open_hdf5(path: str | os.PathLike) -> h5py.File:
    """The file opened read-only; one that HDF5 cannot read raises PrefDataError."""
    try:
        return h5py.File(path, "r")
    except OSError as e:
        raise PrefDataError(f"{path}: not a readable HDF5 file (corrupt or truncated?): {e}") from None


def read_episode_store(group: h5py.Group) -> EpisodeSet:
    return EpisodeSet(
        obs=group["obs"][()], act=group["act"][()], reward=group["reward"][()],
        offsets=group["offsets"][()],
        source_policy=np.array([s.decode() if isinstance(s, bytes) else s for s in group["source_policy"][()]]),
        source_seed=group["source_seed"][()],
        success=group["success"][()] if "success" in group else None,
        physics=group["physics"][()] if "physics" in group else None,
        physics_layout=json.loads(group.attrs.get("physics_layout", "{}")),
    )


class PreferenceDataset:
    """A preference dataset on disk, read lazily.

    Opening reads only attributes. The pool's episodes are loaded on first use (their size is the
    pool's, not the number of pairs), the pair table (about 45 bytes a pair) likewise; segments are
    gathered per request, so a 1M-pair dataset never materialises its pairs' observations.
    """

    def __init__(self, path: str | os.PathLike):
        check_dataset_path(path)
        self.path = Path(path)
        self._file = open_hdf5(self.path)
        try:
            self.attrs = self._checked_attrs()
            self.segment_length = int(self.attrs["segment_length"])
            self.obs_dim = int(self.attrs["obs_dim"])
            self.act_dim = int(self.attrs["act_dim"])
        except PrefDataError:
            self._file.close()
            raise
        except Exception as e:
            self._file.close()
            if isinstance(e, (KeyError, OSError, ValueError)) or from_hdf5(e):
                raise PrefDataError(f"{self.path}: damaged dataset ({e})") from None
            raise
        self._pool: EpisodeSet | None = None
        self._heldout: EpisodeSet | None = None
        self._table: PairTable | None = None
        self._segments: tuple[np.ndarray, np.ndarray] | None = None

    def _checked_attrs(self) -> dict:
        """The root attributes, once nothing leads out of the file, it is a dataset of this schema
        version and its parts fit together; else the first problem, raised."""
        links = link_problems(self._file)
        if links:
            raise PrefDataError(f"{self.path}: {links[0]}")
        check_sizes(self._file, self.path)
        attrs = {k: decode_attr(v) for k, v in self._file.attrs.items()}
        version = attrs.get("schema_version")
        if attrs.get("format") != FORMAT_NAME or version is None:
            raise PrefDataError(f"{self.path}: not a prefdata dataset (no format/schema_version attribute); "
                                "files of other projects are read with `prefdata import`")
        if int(version) != SCHEMA_VERSION:
            raise PrefDataError(f"{self.path}: schema version {version} is not supported "
                                f"(this prefdata reads version {SCHEMA_VERSION})")
        missing = missing_groups(self._file)
        if missing:
            raise PrefDataError(f"{self.path}: {missing[0]}")
        problems = structure_problems(self._file, attrs)
        if problems:
            raise PrefDataError(f"{self.path}: {problems[0]}"
                                + (f" (and {len(problems) - 1} more: prefdata validate lists them)"
                                   if len(problems) > 1 else ""))
        return attrs

    # -- context and size
    def __enter__(self) -> PreferenceDataset:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._file.id.valid:
            self._file.close()

    def __len__(self) -> int:
        if not self._file.id.valid:
            raise PrefDataError(f"{self.path}: the dataset is closed; open it again with prefdata.load")
        return int(self._file["pairs/seg"].shape[0])

    def __repr__(self) -> str:
        return (f"PreferenceDataset({str(self.path)!r}, env={self.attrs.get('env')!r}, pairs={len(self)}, "
                f"H={self.segment_length}, obs_dim={self.obs_dim}, act_dim={self.act_dim})")

    # -- parts, loaded on first use
    def _read(self, fn):
        try:
            return fn()
        except PrefDataError:
            raise
        except Exception as e:
            if isinstance(e, (KeyError, OSError, ValueError)) or from_hdf5(e):
                raise PrefDataError(f"{self.path}: damaged dataset ({e})") from None
            raise

    def _read_store(self, part: str) -> EpisodeSet:
        try:
            return self._read(lambda: read_episode_store(self._file[part]))
        except PrefDataError as e:
            message = str(e).removeprefix("episodes: ")
            if message.startswith(str(self.path)):
                raise
            raise PrefDataError(f"{self.path}: /{part} ({PARTS[part]}): {message}") from None

    @property
    def pool(self) -> EpisodeSet:
        if self._pool is None:
            self._pool = self._read_store("pool")
        return self._pool

    @property
    def has_heldout(self) -> bool:
        return "heldout" in self._file

    @property
    def heldout(self) -> EpisodeSet:
        if not self.has_heldout:
            raise PrefDataError(f"{self.path}: this dataset has no held-out episodes")
        if self._heldout is None:
            self._heldout = self._read_store("heldout")
        return self._heldout

    def heldout_episodes(self) -> Iterator[Episode]:
        """Each held-out episode with ``obs``, ``act``, ``reward`` (and success where stored)."""
        return iter(self.heldout)

    @property
    def table(self) -> PairTable:
        if self._table is None:
            p = self._file["pairs"]
            try:
                self._table = self._read(lambda: PairTable(
                    seg=p["seg"][()], label=p["label"][()], oracle_label=p["oracle_label"][()],
                    corrupted=p["corrupted"][()], annotator=p["annotator"][()]))
            except PrefDataError as e:
                if str(e).startswith(str(self.path)):
                    raise
                raise PrefDataError(f"{self.path}: /pairs/{e}") from None
        return self._table

    @property
    def segment_index(self) -> tuple[np.ndarray, np.ndarray]:
        """(episode, start): (M,) int64 each."""
        if self._segments is None:
            g = self._file["segments"]
            self._segments = self._read(lambda: (g["episode"][()], g["start"][()]))
        return self._segments

    @property
    def queries(self) -> np.ndarray | None:
        """(Q, 2) int64 segment indices of the queries stored for people (/queries/seg), or None."""
        if "queries" not in self._file:
            return None
        return self._read(lambda: self._file["queries/seg"][()])

    # -- gathering
    def segment_steps(self, seg: np.ndarray) -> np.ndarray:
        """Flat pool step indices of segments. seg: (...) int -> (..., H) int64."""
        seg = np.asarray(seg, dtype=np.int64)
        episode, start = self.segment_index
        steps = self.pool.segment_steps(episode[seg.reshape(-1)], start[seg.reshape(-1)], self.segment_length)
        return steps.reshape(seg.shape + (self.segment_length,))

    def pair_arrays(self, idx=None) -> dict[str, np.ndarray]:
        """Gather pairs. idx: None (all), a slice or (N,) int.

        Returns obs (N, 2, H, obs_dim) float32, act (N, 2, H, act_dim) float32, reward (N, 2, H)
        float32, label (N, 2), oracle_label (N, 2), corrupted (N,) bool, annotator (N,) int32,
        seg (N, 2) int64.
        """
        t = self.table
        if idx is None:
            idx = slice(None)
        elif not isinstance(idx, slice):
            given = np.asarray(idx)
            if given.size and given.dtype.kind not in "iu" and not (given.dtype.kind == "b"
                                                                    and given.shape == (len(t),)):
                raise PrefDataError(f"pair_arrays: pair indices must be integers (or a slice), got {given.dtype} "
                                    f"values such as {given.reshape(-1)[:1].tolist()}")
            idx = np.flatnonzero(given) if given.dtype.kind == "b" else given.astype(np.int64)
            if idx.size and (idx.min() < -len(t) or idx.max() >= len(t)):
                raise PrefDataError(f"pair index out of range for a dataset of {len(t)} pairs")
        seg = t.seg[idx]
        steps = self.segment_steps(seg)
        pool = self.pool
        return {
            "obs": pool.obs[steps], "act": pool.act[steps], "reward": pool.reward[steps],
            "label": t.label[idx], "oracle_label": t.oracle_label[idx], "corrupted": t.corrupted[idx],
            "annotator": t.annotator[idx], "seg": seg,
        }

    def content_hash(self) -> str:
        return file_hash(self.path)


def file_hash(path: str | os.PathLike) -> str:
    """sha256 of a file's bytes, read in blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def load(path: str | os.PathLike) -> PreferenceDataset:
    """Open a dataset of this project's format."""
    return PreferenceDataset(path)
