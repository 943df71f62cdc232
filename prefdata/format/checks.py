"""Every check of the format: of what ``write_dataset`` is given (raising), and of a file (each
returning its problems as readable lines): links that lead out of it, its identity and root
attributes, the shapes and indices of its parts, and, reading the data, finite steps and labels that
are distributions. The reader refuses on the first structural problem; ``prefdata validate`` lists
them all."""

from __future__ import annotations

import h5py
import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.episodes import EpisodeSet
from prefdata.format.schema import FORMAT_NAME, PARTS, SCHEMA_VERSION

REQUIRED_ATTRS = ("format", "schema_version", "package_version", "env", "env_id", "obs_keys", "obs_dim",
                  "act_dim", "segment_length", "episode_length", "teacher", "annotators", "n_skipped",
                  "seed", "command")
GROUPS = ("pool", "segments", "pairs")
_STORE_NDIM = {"obs": 2, "act": 2, "reward": 1, "offsets": 1, "source_policy": 1, "source_seed": 1}
_PAIRS = {"seg": ("iu", 2), "label": ("f", 2), "oracle_label": ("f", 2), "corrupted": ("b", 1),
          "annotator": ("iu", 1)}
_MAX_LINK_DEPTH = 4


# ------------------------------------------------------------------------------------------ labels

def label_problem(label: np.ndarray, what: str = "label") -> str | None:
    """The first reason ``label`` is not (N, 2) finite distributions over two outcomes, or None."""
    label = np.asarray(label)
    if label.ndim != 2 or label.shape[1] != 2:
        return f"{what} must have shape (N, 2), got {label.shape}"
    if not np.all(np.isfinite(label)):
        return f"{what} contains NaN or infinite values"
    if np.any(label < 0) or np.any(label > 1):
        return f"{what} values must lie in [0, 1]"
    if np.any(np.abs(label.sum(axis=1) - 1) > 1e-5):
        return f"{what} rows must sum to 1 (a distribution over the two segments)"
    return None


def check_labels(label: np.ndarray, what: str = "label") -> None:
    """Labels must be finite distributions over two outcomes."""
    problem = label_problem(label, what)
    if problem:
        raise PrefDataError(problem)


# --------------------------------------------------------------------------- what the writer is given

def check_parts(pool: EpisodeSet, heldout: EpisodeSet | None, seg_episode: np.ndarray, seg_start: np.ndarray,
                pair_seg: np.ndarray, queries: np.ndarray | None, H: int) -> None:
    """Refuse parts that do not fit together, before anything is written: segments (M,) int64 of H
    steps inside the pool's episodes, pair and query segment indices (N, 2) and (Q, 2) that exist,
    held-out episodes as wide as the pool's."""
    _check_segments(pool, seg_episode, seg_start, H)
    if len(pair_seg) and (pair_seg.min() < 0 or pair_seg.max() >= len(seg_episode)):
        raise PrefDataError("pairs reference segments that do not exist")
    if queries is not None:
        if queries.ndim != 2 or queries.shape[1] != 2:
            raise PrefDataError(f"queries must be (Q, 2) segment indices, got shape {queries.shape}")
        if len(queries) and (queries.min() < 0 or queries.max() >= len(seg_episode)):
            raise PrefDataError("queries reference segments that do not exist")
    if heldout is not None and heldout.obs_dim != pool.obs_dim:
        raise PrefDataError(f"held-out episodes have obs dim {heldout.obs_dim}, pool has {pool.obs_dim}")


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


# ------------------------------------------------------------------------ a file: links and identity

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


def identity_problems(attrs: dict) -> list[str]:
    """Every required root attribute present, the format's name and the schema version this code reads."""
    problems = [f"attribute {key!r} is missing" for key in REQUIRED_ATTRS if key not in attrs]
    if attrs.get("format", FORMAT_NAME) != FORMAT_NAME:
        problems.append(f"attribute format is {attrs.get('format')!r}, expected {FORMAT_NAME!r}")
    if "schema_version" in attrs and attrs["schema_version"] != SCHEMA_VERSION:
        problems.append(f"schema version {attrs['schema_version']} is not {SCHEMA_VERSION}")
    return problems


def missing_groups(f: h5py.File) -> list[str]:
    """The groups every dataset has (the pool, segments and pairs) that this file lacks."""
    return [f"missing group /{key}" for key in GROUPS if key not in f]


# ------------------------------------------------------------------------- a file: root attributes

def _positive_int(value) -> bool:
    return bool(isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)) and value >= 1)


def attribute_problems(f: h5py.File, attrs: dict) -> list[str]:
    """Root attributes every reader relies on, checked without reading data: segment_length,
    episode_length, obs_dim and act_dim positive integers; annotators a JSON list of entries with
    ``id`` (their position) and ``name``; mean_return, when present, a finite number; n_pairs and
    n_segments the row counts of /pairs/seg and /segments/episode."""
    problems = [f"attribute {key} is {attrs[key]!r}, expected a whole number >= 1"
                for key in ("segment_length", "episode_length", "obs_dim", "act_dim")
                if key in attrs and not _positive_int(attrs[key])]
    if "annotators" in attrs:
        problems += _annotator_problems(attrs["annotators"])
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


def _annotator_problems(annotators) -> list[str]:
    if not isinstance(annotators, list):
        return [f"attribute annotators is {type(annotators).__name__} {str(annotators)[:40]!r}, expected "
                "a JSON list of annotators"]
    for k, a in enumerate(annotators):
        if not isinstance(a, dict) or a.get("id") != k or not isinstance(a.get("name"), str):
            return [f"attribute annotators entry {k} is {str(a)[:60]!r}, expected an object with id {k} and a name"]
    return []


# ------------------------------------------------------------------------------ a file: structure

def structure_problems(f: h5py.File, attrs: dict) -> list[str]:
    """Every shape and index of a dataset checked against the others, vectorised and without reading
    observations: episode offsets, obs/act widths against obs_dim/act_dim, segments inside their
    episodes (start + segment_length included), pair and query segment indices, annotator indices,
    numeric labels; and the root attributes (``attribute_problems``). Each problem names the part
    and the first bad row. A part that later parts index into stops the check where it is broken."""
    problems: list[str] = _kind_problems(f) or attribute_problems(f, attrs)
    if problems:
        return problems
    lengths = None
    for part in PARTS:
        if part in f:
            found, part_lengths = _store_problems(f[part], part, attrs.get("obs_dim"), attrs.get("act_dim"))
            problems += found
            lengths = part_lengths if part == "pool" else lengths
    if lengths is None:
        return problems
    found, n_segments = _segment_problems(f["segments"], lengths, int(attrs["segment_length"]))
    problems += found
    if n_segments is None:
        return problems
    p = f["pairs"]
    missing = [k for k in _PAIRS if k not in p]
    if missing:
        return problems + [f"/pairs has no {', '.join(missing)}"]
    problems += _pair_shape_problems(p)
    if not problems:
        problems += _pair_index_problems(p, n_segments, attrs.get("annotators"))
    if "queries" in f:
        problems += _query_problems(f["queries"], n_segments)
    return problems


_GROUPS = (*PARTS, "segments", "pairs", "queries")
"""The format's groups; every member of each is an array."""


def _kind_problems(f: h5py.File) -> list[str]:
    """The format's groups that are not groups, and their members that are not arrays (a damaged or
    hand-made file can hold a named datatype or a group where an array belongs)."""
    problems = []
    for name in _GROUPS:
        if name not in f:
            continue
        g = f[name]
        if not isinstance(g, h5py.Group):
            problems.append(f"/{name} is a {type(g).__name__}, not a group")
            continue
        problems += [f"/{name}/{k} is a {type(g[k]).__name__}, not an array" for k in g
                     if not isinstance(g[k], h5py.Dataset)]
    return problems


def _first_bad(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask.reshape(len(mask), -1).any(axis=1))[0])


def _store_problems(g: h5py.Group, part: str, obs_dim, act_dim) -> tuple[list[str], np.ndarray | None]:
    """Shapes of one episode store and its offsets; returns the problems and the episode lengths."""
    where = f"/{part} ({PARTS[part]})"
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


def _segment_problems(g: h5py.Group, lengths: np.ndarray, H: int) -> tuple[list[str], int | None]:
    """The segment index against the pool's episode lengths (E,); returns the problems and the
    number of segments, None where the index is too broken for pairs and queries to be checked."""
    if any(k not in g for k in ("episode", "start")):
        return ["/segments needs episode and start"], None
    episode, start = g["episode"][()], g["start"][()]
    if episode.ndim != 1 or episode.shape != start.shape:
        return [f"/segments: episode {episode.shape} and start {start.shape} must be (M,) each"], None
    found = _index_problems("/segments/episode", episode, len(lengths), "pool episodes")
    if found or start.dtype.kind not in "iu":
        return found or ["/segments/start holds non-integer values"], None
    past = (start < 0) | (start + H > lengths[episode])
    if past.any():
        row = _first_bad(past)
        return [f"/segments row {row}: a segment of {H} steps from step {start[row]} does not fit in "
                f"pool episode {episode[row]} ({lengths[episode[row]]} steps)"], len(episode)
    return [], len(episode)


def _pair_shape_problems(p: h5py.Group) -> list[str]:
    n = p["seg"].shape[0]
    problems = []
    for key, (kinds, ndim) in _PAIRS.items():
        shape = p[key].shape
        if shape[:1] != (n,) or (ndim == 2 and shape[1:] != (2,)) or len(shape) != ndim:
            problems.append(f"/pairs/{key} has shape {shape}, expected ({n}{', 2' if ndim == 2 else ''})")
        elif p[key].dtype.kind not in kinds:
            problems.append(f"/pairs/{key} holds {p[key].dtype} values, expected "
                            + {"f": "numbers", "b": "booleans", "iu": "integers"}[kinds])
    return problems


def _pair_index_problems(p: h5py.Group, n_segments: int, annotators) -> list[str]:
    problems = _index_problems("/pairs/seg", p["seg"][()], n_segments, "segments")
    if isinstance(annotators, list) and p["seg"].shape[0]:
        problems += _index_problems("/pairs/annotator", p["annotator"][()], len(annotators),
                                    "annotators of the attributes")
    return problems


def _query_problems(q: h5py.Group, n_segments: int) -> list[str]:
    seg = q["seg"][()] if "seg" in q else np.zeros((0, 0))
    if seg.ndim != 2 or seg.shape[1:] != (2,):
        return [f"/queries/seg has shape {seg.shape}, expected (Q, 2)"]
    return _index_problems("/queries/seg", seg, n_segments, "segments")


# ---------------------------------------------------------------------------- a file: its content

def content_problems(f: h5py.File) -> list[str]:
    """What the structure check leaves out because it reads data: every step of the episode stores
    finite (their dtypes are structure), every label and oracle label a distribution. For a file
    whose structure has no problems."""
    problems = [f"/{part}/{key} contains NaN or infinite values" for part in PARTS if part in f
                for key in ("obs", "act", "reward") if not np.all(np.isfinite(f[part][key][()]))]
    labels = (label_problem(f["pairs"][key][()], f"/pairs/{key}") for key in ("label", "oracle_label"))
    return problems + [p for p in labels if p]
