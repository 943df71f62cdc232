"""``prefdata validate``: check a dataset file and name every problem found."""

from __future__ import annotations

import os

import h5py
import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.format import FORMAT_NAME, SCHEMA_VERSION, decode_attr

REQUIRED_ATTRS = ("format", "schema_version", "package_version", "env", "env_id", "obs_keys", "obs_dim",
                  "act_dim", "segment_length", "episode_length", "teacher", "annotators", "n_skipped",
                  "seed", "command")
WARNING = "warning: "
_STORE = {"obs": 2, "act": 2, "reward": 1, "offsets": 1, "source_policy": 1, "source_seed": 1}


def _check_store(f: h5py.File, name: str, obs_dim, act_dim, problems: list[str]) -> np.ndarray | None:
    if name not in f:
        problems.append(f"missing group /{name}")
        return None
    g = f[name]
    for key, ndim in _STORE.items():
        if key not in g:
            problems.append(f"/{name}/{key} is missing")
        elif g[key].ndim != ndim:
            problems.append(f"/{name}/{key} should have {ndim} dimensions, has shape {g[key].shape}")
    if any(k not in g for k in _STORE):
        return None
    offsets = g["offsets"][()]
    steps = int(offsets[-1]) if len(offsets) else 0
    if len(offsets) < 2 or offsets[0] != 0 or np.any(np.diff(offsets) <= 0):
        problems.append(f"/{name}/offsets must start at 0 and strictly increase")
    for key in ("obs", "act", "reward"):
        if g[key].shape[0] != steps:
            problems.append(f"/{name}/{key} has {g[key].shape[0]} steps, offsets say {steps}")
        if g[key].dtype != np.float32:
            problems.append(f"/{name}/{key} should be float32, is {g[key].dtype}")
        data = g[key][()]
        if not np.all(np.isfinite(data)):
            problems.append(f"/{name}/{key} contains NaN or infinite values")
    if obs_dim is not None and g["obs"].ndim == 2 and g["obs"].shape[1] != obs_dim:
        problems.append(f"/{name}/obs has dim {g['obs'].shape[1]}, attribute obs_dim is {obs_dim}")
    if act_dim is not None and g["act"].ndim == 2 and g["act"].shape[1] != act_dim:
        problems.append(f"/{name}/act has dim {g['act'].shape[1]}, attribute act_dim is {act_dim}")
    for key in ("source_policy", "source_seed"):
        if g[key].shape[0] != len(offsets) - 1:
            problems.append(f"/{name}/{key} has {g[key].shape[0]} entries for {len(offsets) - 1} episodes")
    for key in ("success", "physics"):
        if key in g and g[key].shape[0] != steps:
            problems.append(f"/{name}/{key} has {g[key].shape[0]} steps, offsets say {steps}")
    return offsets


def is_error(problem: str) -> bool:
    """Problems that make a file invalid; the rest (no held-out episodes, no pairs) are warnings."""
    return not problem.startswith(WARNING)


def validate(path: str | os.PathLike) -> list[str]:
    """Every problem found in the file, as readable lines (warnings start with 'warning: ');
    the file is valid when none is an error."""
    try:
        return _problems(path)
    except OSError as e:  # h5py finds a damaged chunk only when it reads it
        return [f"{path}: damaged data, the file is corrupt or was cut short ({e})"]


def _problems(path: str | os.PathLike) -> list[str]:
    problems: list[str] = []
    try:
        f = h5py.File(path, "r")
    except FileNotFoundError:
        return [f"{path}: no such file"]
    except OSError as e:
        return [f"{path}: not a readable HDF5 file (corrupt or truncated?): {e}"]
    with f:
        attrs = {k: decode_attr(v) for k, v in f.attrs.items()}
        for key in REQUIRED_ATTRS:
            if key not in attrs:
                problems.append(f"attribute {key!r} is missing")
        if attrs.get("format", FORMAT_NAME) != FORMAT_NAME:
            problems.append(f"attribute format is {attrs.get('format')!r}, expected {FORMAT_NAME!r}")
        if "schema_version" in attrs and attrs["schema_version"] != SCHEMA_VERSION:
            problems.append(f"schema version {attrs['schema_version']} is not {SCHEMA_VERSION}")
        H = attrs.get("segment_length")
        offsets = _check_store(f, "pool", attrs.get("obs_dim"), attrs.get("act_dim"), problems)
        if "heldout" in f:
            _check_store(f, "heldout", attrs.get("obs_dim"), attrs.get("act_dim"), problems)
        else:
            problems.append(f"{WARNING}no /heldout group: learned rewards cannot be evaluated on held-out episodes")
        n_seg = None
        if "segments" not in f or any(k not in f["segments"] for k in ("episode", "start")):
            problems.append("/segments/episode and /segments/start are required")
        elif offsets is not None and H is not None:
            ep, st = f["segments/episode"][()], f["segments/start"][()]
            n_seg = len(ep)
            if len(st) != n_seg:
                problems.append(f"/segments/start has {len(st)} rows, /segments/episode {n_seg}")
            elif n_seg:
                n_ep = len(offsets) - 1
                if ep.min() < 0 or ep.max() >= n_ep:
                    problems.append(f"/segments/episode points outside the pool's {n_ep} episodes")
                else:
                    lengths = np.diff(offsets)
                    bad = int(np.sum((st < 0) | (st + H > lengths[ep])))
                    if bad:
                        problems.append(f"{bad} segments of length {H} run past the end of their episodes")
        _check_pairs(f, attrs, n_seg, problems)
        if "queries" in f:
            q = f["queries/seg"][()] if "seg" in f["queries"] else None
            if q is None or q.ndim != 2 or q.shape[1:] != (2,):
                problems.append("/queries/seg should be a (Q, 2) array of segment indices")
            elif n_seg is not None and len(q) and (q.min() < 0 or q.max() >= n_seg):
                problems.append(f"/queries/seg points outside the {n_seg} segments")
    return problems


def _check_pairs(f: h5py.File, attrs: dict, n_seg: int | None, problems: list[str]) -> None:
    keys = {"seg": (2, "int"), "label": (2, "float"), "oracle_label": (2, "float"),
            "corrupted": (1, "bool"), "annotator": (1, "int")}
    if "pairs" not in f:
        problems.append("missing group /pairs")
        return
    p = f["pairs"]
    missing = [k for k in keys if k not in p]
    for k in missing:
        problems.append(f"/pairs/{k} is missing")
    if missing:
        return
    n = p["seg"].shape[0]
    for k, (ndim, _) in keys.items():
        if p[k].shape[0] != n:
            problems.append(f"/pairs/{k} has {p[k].shape[0]} rows, /pairs/seg has {n}")
        if ndim == 2 and p[k].shape[1:] != (2,):
            problems.append(f"/pairs/{k} should be (N, 2), is {p[k].shape}")
    if n == 0:
        if "queries" not in f:
            problems.append(f"{WARNING}the dataset has no pairs (a pool only: label it with `prefdata generate --source`)")
        return
    seg = p["seg"][()]
    if n_seg is not None and (seg.min() < 0 or seg.max() >= n_seg):
        problems.append(f"/pairs/seg points outside the {n_seg} segments")
    for k in ("label", "oracle_label"):
        y = p[k][()]
        if not np.all(np.isfinite(y)):
            problems.append(f"/pairs/{k} contains NaN")
        elif np.any(y < 0) or np.any(y > 1) or np.any(np.abs(y.sum(1) - 1) > 1e-5):
            problems.append(f"/pairs/{k} rows must be distributions in [0, 1] summing to 1")
    annotators = attrs.get("annotators")
    if isinstance(annotators, list):
        a = p["annotator"][()]
        if a.min() < 0 or a.max() >= len(annotators):
            problems.append(f"/pairs/annotator points outside the {len(annotators)} annotators in the attributes")


def check_or_raise(path: str | os.PathLike) -> None:
    problems = [p for p in validate(path) if is_error(p)]
    if problems:
        raise PrefDataError(f"{path} is not a valid dataset:\n  " + "\n  ".join(problems))
