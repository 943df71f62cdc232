"""``prefdata validate``: check a dataset file and name every problem found."""

from __future__ import annotations

import os

import h5py
import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.common.paths import check_regular_file
from prefdata.format import FORMAT_NAME, SCHEMA_VERSION, decode_attr, link_problems, structure_problems

REQUIRED_ATTRS = ("format", "schema_version", "package_version", "env", "env_id", "obs_keys", "obs_dim",
                  "act_dim", "segment_length", "episode_length", "teacher", "annotators", "n_skipped",
                  "seed", "command")
WARNING = "warning: "


def _data_problems(g: h5py.Group, name: str) -> list[str]:
    """What the structure check leaves out because it reads data: types and finiteness of the steps."""
    problems = []
    for key in ("obs", "act", "reward"):  # their dtypes are part of the structure check
        if not np.all(np.isfinite(g[key][()])):
            problems.append(f"/{name}/{key} contains NaN or infinite values")
    return problems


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


def _problems(path: str | os.PathLike) -> list[str]:  # noqa: C901 (a flat list of independent checks)
    problems: list[str] = []
    if not os.path.exists(path):
        raise PrefDataError(f"{path}: no such file")
    if os.path.isdir(path):
        raise PrefDataError(f"{path} is a directory, not a dataset file")
    check_regular_file(path)  # a FIFO would block h5py's open for ever
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        return [f"{path}: not a readable HDF5 file (corrupt or truncated?): {e}"]
    with f:
        links = link_problems(f)
        if links:  # nothing more is read: every further check would follow them
            return links
        attrs = {k: decode_attr(v) for k, v in f.attrs.items()}
        for key in REQUIRED_ATTRS:
            if key not in attrs:
                problems.append(f"attribute {key!r} is missing")
        if attrs.get("format", FORMAT_NAME) != FORMAT_NAME:
            problems.append(f"attribute format is {attrs.get('format')!r}, expected {FORMAT_NAME!r}")
        if "schema_version" in attrs and attrs["schema_version"] != SCHEMA_VERSION:
            problems.append(f"schema version {attrs['schema_version']} is not {SCHEMA_VERSION}")
        groups = [k for k in ("pool", "segments", "pairs") if k not in f]
        problems += [f"missing group /{k}" for k in groups]
        if "heldout" not in f:
            problems.append(f"{WARNING}no /heldout group: learned rewards cannot be evaluated on held-out episodes")
        if groups or "segment_length" not in attrs:
            return problems
        structure = structure_problems(f, attrs)
        problems += structure
        if structure:
            return problems
        for name in ("pool", "heldout"):
            if name in f:
                problems += _data_problems(f[name], name)
        _check_pairs(f, problems)
    return problems


def _check_pairs(f: h5py.File, problems: list[str]) -> None:
    p = f["pairs"]
    if p["seg"].shape[0] == 0:
        if "queries" not in f:
            problems.append(f"{WARNING}the dataset has no pairs (a pool only: label it with `prefdata generate --source`)")
        return
    for k in ("label", "oracle_label"):
        y = p[k][()]
        if not np.all(np.isfinite(y)):
            problems.append(f"/pairs/{k} contains NaN")
        elif np.any(y < 0) or np.any(y > 1) or np.any(np.abs(y.sum(1) - 1) > 1e-5):
            problems.append(f"/pairs/{k} rows must be distributions in [0, 1] summing to 1")


def check_or_raise(path: str | os.PathLike) -> None:
    problems = [p for p in validate(path) if is_error(p)]
    if problems:
        raise PrefDataError(f"{path} is not a valid dataset:\n  " + "\n  ".join(problems))
