"""The HDF5 preference-dataset format, version 1 (documented in docs/format.md).

Layout::

    /                 attrs: schema_version, package_version, env, env_id, domain, obs_keys, obs_dim,
                      act_dim, segment_length, episode_length, teacher, annotators, crowd_mode,
                      n_skipped, seed, seeds, query_selection, source, command, ...
    /pool/            the segment pool, episodes stored once (an episode store, below)
    /heldout/         full held-out episodes that no pair touches (an episode store)
    /segments/episode (M,) int64   episode index into /pool
    /segments/start   (M,) int64   first step of the segment inside its episode
    /pairs/seg        (N, 2) int64 segment indices (first, second)
    /pairs/label      (N, 2) float32 label distribution, [:, 1] = P(second preferred)
    /pairs/oracle_label (N, 2) float32
    /pairs/corrupted  (N,) bool
    /pairs/annotator  (N,) int32   index into the ``annotators`` attribute
    /queries/seg      (Q, 2) int64 optional: queries for people to label (docs/format.md, "Optional parts for labelling by hand")

An episode store holds ``obs`` (S, obs_dim) float32, ``act`` (S, act_dim) float32, ``reward`` (S,)
float32, ``offsets`` (E + 1,) int64, ``source_policy`` (E,) str, ``source_seed`` (E,) int64, and
optionally ``success`` (S,) bool and ``physics`` (S, P) float64 (attrs: physics layout).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from prefdata.common.atomic import atomic_path
from prefdata.common.errors import PrefDataError
from prefdata.common.paths import check_regular_file
from prefdata.common.version import __version__
from prefdata.episodes import Episode, EpisodeSet

SCHEMA_VERSION = 1
FORMAT_NAME = "prefdata"
_CHUNK_ROWS = 4096
_STR = h5py.string_dtype("utf-8")


@dataclass
class PairTable:
    """The labelled pairs. seg: (N, 2) int64; label, oracle_label: (N, 2) float32;
    corrupted: (N,) bool; annotator: (N,) int32."""

    seg: np.ndarray
    label: np.ndarray
    oracle_label: np.ndarray
    corrupted: np.ndarray
    annotator: np.ndarray

    def __post_init__(self) -> None:
        self.seg = np.asarray(self.seg, dtype=np.int64).reshape(-1, 2)
        n = len(self.seg)
        self.label = np.asarray(self.label, dtype=np.float32).reshape(n, 2)
        self.oracle_label = np.asarray(self.oracle_label, dtype=np.float32).reshape(n, 2)
        self.corrupted = np.asarray(self.corrupted, dtype=bool).reshape(n)
        self.annotator = np.asarray(self.annotator, dtype=np.int32).reshape(n)
        check_labels(self.label, "label")

    def __len__(self) -> int:
        return len(self.seg)


def check_labels(label: np.ndarray, what: str = "label") -> None:
    """Labels must be finite distributions over two outcomes."""
    label = np.asarray(label)
    if label.ndim != 2 or label.shape[1] != 2:
        raise PrefDataError(f"{what} must have shape (N, 2), got {label.shape}")
    if not np.all(np.isfinite(label)):
        raise PrefDataError(f"{what} contains NaN or infinite values")
    if np.any(label < 0) or np.any(label > 1):
        raise PrefDataError(f"{what} values must lie in [0, 1]")
    if np.any(np.abs(label.sum(axis=1) - 1) > 1e-5):
        raise PrefDataError(f"{what} rows must sum to 1 (a distribution over the two segments)")


# ----------------------------------------------------------------------------------------- writing

def _dataset(group: h5py.Group, name: str, data: np.ndarray, compress: bool = True) -> None:
    data = np.asarray(data)
    kwargs: dict = {"track_times": False}
    if compress and data.size:
        rows = max(1, min(len(data), _CHUNK_ROWS))
        kwargs.update(chunks=(rows,) + data.shape[1:], compression="gzip", compression_opts=4, shuffle=True)
    group.create_dataset(name, data=data, **kwargs)


def _encode_attr(value):
    if isinstance(value, (dict, list, tuple)):
        return json.dumps(value, sort_keys=True)
    if value is None:
        return "null"
    return value


def decode_attr(value):
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, str) and value[:1] in ("{", "[") or value == "null":
        try:
            return json.loads(value)
        except json.JSONDecodeError:
            return value
    if isinstance(value, np.generic):
        return value.item()
    return value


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
    H = int(attrs["segment_length"])
    seg_episode = np.asarray(seg_episode, dtype=np.int64)
    seg_start = np.asarray(seg_start, dtype=np.int64)
    _check_segments(pool, seg_episode, seg_start, H)
    if len(pairs) and (pairs.seg.min() < 0 or pairs.seg.max() >= len(seg_episode)):
        raise PrefDataError("pairs reference segments that do not exist")
    if queries is not None:
        queries = np.asarray(queries, dtype=np.int64)
        if queries.ndim != 2 or queries.shape[1] != 2:
            raise PrefDataError(f"queries must be (Q, 2) segment indices, got shape {queries.shape}")
        if len(queries) and (queries.min() < 0 or queries.max() >= len(seg_episode)):
            raise PrefDataError("queries reference segments that do not exist")
    if heldout is not None and heldout.obs_dim != pool.obs_dim:
        raise PrefDataError(f"held-out episodes have obs dim {heldout.obs_dim}, pool has {pool.obs_dim}")
    full = {
        "format": FORMAT_NAME, "schema_version": SCHEMA_VERSION, "package_version": __version__,
        "obs_dim": pool.obs_dim, "act_dim": pool.act_dim, "n_pairs": len(pairs),
        "n_segments": len(seg_episode), "n_pool_episodes": pool.n_episodes,
        "n_heldout_episodes": 0 if heldout is None else heldout.n_episodes,
        **attrs,
    }
    with atomic_path(path, force=force) as tmp:
        with h5py.File(tmp, "w", track_order=True) as f:
            for key in sorted(full):
                f.attrs[key] = _encode_attr(full[key])
            write_episode_store(f.create_group("pool"), pool)
            if heldout is not None:
                write_episode_store(f.create_group("heldout"), heldout)
            g = f.create_group("segments")
            _dataset(g, "episode", seg_episode)
            _dataset(g, "start", seg_start)
            p = f.create_group("pairs")
            _dataset(p, "seg", pairs.seg)
            _dataset(p, "label", pairs.label)
            _dataset(p, "oracle_label", pairs.oracle_label)
            _dataset(p, "corrupted", pairs.corrupted)
            _dataset(p, "annotator", pairs.annotator)
            if queries is not None:
                _dataset(f.create_group("queries"), "seg", queries)
    return Path(path)


def _check_segments(pool: EpisodeSet, episode: np.ndarray, start: np.ndarray, H: int) -> None:
    if episode.shape != start.shape or episode.ndim != 1:
        raise PrefDataError("segments: episode and start must be (M,) arrays of the same length")
    if len(episode) == 0:
        return
    if episode.min() < 0 or episode.max() >= pool.n_episodes:
        raise PrefDataError("segments reference episodes outside the pool")
    lengths, step = pool.lengths, 1 << 20  # by chunks: at 10M pairs one temporary over all segments is 160 MB
    past_end = any(np.any(start[a:a + step] + H > lengths[episode[a:a + step]]) for a in range(0, len(episode), step))
    if start.min() < 0 or past_end:
        raise PrefDataError(f"segments of length {H} run past the end of their episodes")


# ----------------------------------------------------------------------------------------- reading

_STORE_NDIM = {"obs": 2, "act": 2, "reward": 1, "offsets": 1, "source_policy": 1, "source_seed": 1}
_PAIRS = {"seg": ("iu", 2), "label": ("f", 2), "oracle_label": ("f", 2), "corrupted": ("b", 1),
          "annotator": ("iu", 1)}
_PARTS = {"pool": "the pool", "heldout": "the held-out episodes"}


def _first_bad(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask.reshape(len(mask), -1).any(axis=1))[0])


def _store_problems(g: h5py.Group, part: str, obs_dim, act_dim) -> tuple[list[str], np.ndarray | None]:
    """Shapes of one episode store and its offsets; returns the problems and the episode lengths."""
    where = f"/{part} ({_PARTS[part]})"
    missing = [k for k in _STORE_NDIM if k not in g]
    if missing:
        return [f"{where} has no {', '.join(missing)}"], None
    wrong = [f"{where}: {k} should have {n} dimensions, has shape {g[k].shape}"
             for k, n in _STORE_NDIM.items() if g[k].ndim != n]
    wrong += [f"{where}: {k} should be float32, is {g[k].dtype}" for k in ("obs", "act", "reward")
              if g[k].dtype != np.float32]
    if wrong:
        return wrong, None
    offsets = g["offsets"][()]
    if offsets.dtype.kind not in "iu" or len(offsets) < 2 or offsets[0] != 0:
        return [f"{where}: offsets must be integers starting at 0, one more than the episodes"], None
    if np.any(np.diff(offsets) <= 0):
        return [f"{where}: offsets must strictly increase; episode {_first_bad(np.diff(offsets) <= 0)} "
                "has no steps or a negative length"], None
    steps, n_episodes = int(offsets[-1]), len(offsets) - 1
    problems = [f"{where}: {k} has {g[k].shape[0]} steps, the offsets say {steps}"
                for k in ("obs", "act", "reward", "success", "physics") if k in g and g[k].shape[0] != steps]
    problems += [f"{where}: {k} has {g[k].shape[0]} entries for {n_episodes} episodes"
                 for k in ("source_policy", "source_seed") if g[k].shape[0] != n_episodes]
    for key, dim, attr in (("obs", obs_dim, "obs_dim"), ("act", act_dim, "act_dim")):
        if dim is not None and g[key].shape[1] != int(dim):
            problems.append(f"{where}: {key} has {g[key].shape[1]} columns, the attribute {attr} says {dim}")
    return problems, np.diff(offsets)


def _index_problems(name: str, index: np.ndarray, size: int, of: str) -> list[str]:
    if index.dtype.kind not in "iu":
        return [f"{name} holds {index.dtype} values, not integer indices"]
    bad = (index < 0) | (index >= size)
    if len(index) and bad.any():
        row = _first_bad(bad)
        return [f"{name} row {row} is {index[row].tolist()}, outside the {size} {of}"]
    return []


_MAX_LINK_DEPTH = 4


def link_problems(f: h5py.Group) -> list[str]:
    """Every place where the file's data would come from another file, found without following it:
    external links, datasets with external storage, virtual datasets (and soft links, which the
    format never writes). A dataset must hold its own data, so these are refused on load and by
    validate, and export never copies an outside file's bytes."""
    problems: list[str] = []

    def walk(group: h5py.Group, prefix: str, depth: int) -> None:
        for name in group:
            where = f"{prefix}/{name}"
            link = group.get(name, getlink=True)
            if isinstance(link, h5py.ExternalLink):
                problems.append(f"{where} is an external link to {link.filename}:{link.path}")
                continue
            if isinstance(link, h5py.SoftLink):
                problems.append(f"{where} is a soft link to {link.path}")
                continue
            obj = group.get(name)
            if isinstance(obj, h5py.Dataset):
                if obj.external:
                    problems.append(f"{where} keeps its data in the external file {obj.external[0][0]!r}")
                elif obj.is_virtual:
                    sources = sorted({m.file_name for m in obj.virtual_sources()})
                    problems.append(f"{where} is a virtual dataset mapping {', '.join(map(repr, sources))}")
            elif isinstance(obj, h5py.Group) and depth < _MAX_LINK_DEPTH:
                walk(obj, where, depth + 1)

    walk(f, "", 0)
    return [f"{p}; a dataset must hold its own data (external links, external storage and virtual datasets "
            "are refused)" for p in problems]


def _positive_int(value) -> bool:
    return bool(isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)) and value >= 1)


def attribute_problems(f: h5py.File, attrs: dict) -> list[str]:
    """Root attributes every reader relies on, checked without reading data: segment_length,
    episode_length, obs_dim and act_dim positive integers; annotators a JSON list of entries with
    ``id`` (their position) and ``name``; mean_return, when present, a finite number; n_pairs and
    n_segments the row counts of /pairs/seg and /segments/episode."""
    problems = []
    for key in ("segment_length", "episode_length", "obs_dim", "act_dim"):
        if key in attrs and not _positive_int(attrs[key]):
            problems.append(f"attribute {key} is {attrs[key]!r}, expected a whole number >= 1")
    if "annotators" in attrs:
        annotators = attrs["annotators"]
        if not isinstance(annotators, list):
            problems.append(f"attribute annotators is {type(annotators).__name__} {str(annotators)[:40]!r}, expected "
                            "a JSON list of annotators")
        else:
            for k, a in enumerate(annotators):
                if not isinstance(a, dict) or a.get("id") != k or not isinstance(a.get("name"), str):
                    problems.append(f"attribute annotators entry {k} is {str(a)[:60]!r}, expected an object with "
                                    f"id {k} and a name")
                    break
    if attrs.get("mean_return") is not None:
        value = attrs["mean_return"]
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not np.isfinite(value):
            problems.append(f"attribute mean_return is {value!r}, expected a finite number")
    for key, part in (("n_pairs", "pairs/seg"), ("n_segments", "segments/episode")):
        if key in attrs and part in f and isinstance(f[part], h5py.Dataset):
            rows, value = (f[part].shape[0] if f[part].shape else 0), attrs[key]
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value != rows:
                problems.append(f"attribute {key} is {attrs[key]!r}, but /{part} has {rows} rows")
    return problems


def structure_problems(f: h5py.File, attrs: dict) -> list[str]:  # noqa: C901 (a flat list of independent structural checks)
    """Every shape and index of a dataset checked against the others, vectorised and without reading
    observations: episode offsets, obs/act widths against obs_dim/act_dim, segments inside their
    episodes (start + segment_length included), pair and query segment indices, annotator indices,
    numeric labels; and the root attributes (``attribute_problems``). Each problem names the part
    and the first bad row."""
    problems: list[str] = attribute_problems(f, attrs)
    if problems:
        return problems
    lengths = None
    for part in _PARTS:
        if part in f:
            found, part_lengths = _store_problems(f[part], part, attrs.get("obs_dim"), attrs.get("act_dim"))
            problems += found
            lengths = part_lengths if part == "pool" else lengths
    if lengths is None:
        return problems
    g = f["segments"]
    if any(k not in g for k in ("episode", "start")):
        return problems + ["/segments needs episode and start"]
    episode, start = g["episode"][()], g["start"][()]
    if episode.ndim != 1 or episode.shape != start.shape:
        return problems + [f"/segments: episode {episode.shape} and start {start.shape} must be (M,) each"]
    found = _index_problems("/segments/episode", episode, len(lengths), "pool episodes")
    if found or start.dtype.kind not in "iu":
        return problems + found + (["/segments/start holds non-integer values"] if not found else [])
    H = int(attrs["segment_length"])
    past = (start < 0) | (start + H > lengths[episode])
    if past.any():
        row = _first_bad(past)
        problems.append(f"/segments row {row}: a segment of {H} steps from step {start[row]} does not fit in "
                        f"pool episode {episode[row]} ({lengths[episode[row]]} steps)")
    p = f["pairs"]
    missing = [k for k in _PAIRS if k not in p]
    if missing:
        return problems + [f"/pairs has no {', '.join(missing)}"]
    n = p["seg"].shape[0]
    for key, (kinds, ndim) in _PAIRS.items():
        shape = p[key].shape
        if shape[:1] != (n,) or (ndim == 2 and shape[1:] != (2,)) or len(shape) != ndim:
            problems.append(f"/pairs/{key} has shape {shape}, expected ({n}{', 2' if ndim == 2 else ''})")
        elif p[key].dtype.kind not in kinds:
            problems.append(f"/pairs/{key} holds {p[key].dtype} values, expected "
                            + {"f": "numbers", "b": "booleans", "iu": "integers"}[kinds])
    if not problems:
        problems += _index_problems("/pairs/seg", p["seg"][()], len(episode), "segments")
        annotators = attrs.get("annotators")
        if isinstance(annotators, list) and n:
            problems += _index_problems("/pairs/annotator", p["annotator"][()], len(annotators),
                                        "annotators of the attributes")
    if "queries" in f:
        q = f["queries"]["seg"][()] if "seg" in f["queries"] else np.zeros((0, 0))
        problems += ([f"/queries/seg has shape {q.shape}, expected (Q, 2)"] if q.ndim != 2 or q.shape[1:] != (2,)
                     else _index_problems("/queries/seg", q, len(episode), "segments"))
    return problems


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

    def __init__(self, path: str | os.PathLike):  # noqa: C901 (opening checks in order, each a refusal)
        if not str(path):
            raise PrefDataError("no dataset path given (an empty string)")
        self.path = Path(path)
        if not self.path.exists():
            raise PrefDataError(f"{self.path}: no such file")
        if self.path.is_dir():
            raise PrefDataError(f"{self.path} is a directory, not a dataset file")
        check_regular_file(self.path)  # a FIFO would block h5py's open for ever
        try:
            self._file = h5py.File(self.path, "r")
        except OSError as e:
            raise PrefDataError(f"{self.path}: not a readable HDF5 file (corrupt or truncated?): {e}") from None
        try:
            links = link_problems(self._file)
            if links:
                raise PrefDataError(f"{self.path}: {links[0]}")
            self.attrs = {k: decode_attr(v) for k, v in self._file.attrs.items()}
            version = self.attrs.get("schema_version")
            if self.attrs.get("format") != FORMAT_NAME or version is None:
                raise PrefDataError(f"{self.path}: not a prefdata dataset (no format/schema_version attribute); "
                                    "files of other projects are read with `prefdata import`")
            if int(version) != SCHEMA_VERSION:
                raise PrefDataError(f"{self.path}: schema version {version} is not supported "
                                    f"(this prefdata reads version {SCHEMA_VERSION})")
            for key in ("pool", "segments", "pairs"):
                if key not in self._file:
                    raise PrefDataError(f"{self.path}: missing group /{key}")
            problems = structure_problems(self._file, self.attrs)
            if problems:
                raise PrefDataError(f"{self.path}: {problems[0]}"
                                    + (f" (and {len(problems) - 1} more: prefdata validate lists them)"
                                       if len(problems) > 1 else ""))
            self.segment_length = int(self.attrs["segment_length"])
            self.obs_dim = int(self.attrs["obs_dim"])
            self.act_dim = int(self.attrs["act_dim"])
        except PrefDataError:
            self._file.close()
            raise
        except (KeyError, OSError, ValueError) as e:
            self._file.close()
            raise PrefDataError(f"{self.path}: damaged dataset ({e})") from None
        self._pool: EpisodeSet | None = None
        self._heldout: EpisodeSet | None = None
        self._table: PairTable | None = None
        self._segments: tuple[np.ndarray, np.ndarray] | None = None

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
        except (KeyError, OSError, ValueError) as e:
            raise PrefDataError(f"{self.path}: damaged dataset ({e})") from None

    def _read_store(self, part: str) -> EpisodeSet:
        try:
            return self._read(lambda: read_episode_store(self._file[part]))
        except PrefDataError as e:
            message = str(e).removeprefix("episodes: ")
            if message.startswith(str(self.path)):
                raise
            raise PrefDataError(f"{self.path}: /{part} ({_PARTS[part]}): {message}") from None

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
