"""``prefdata validate``: every problem of a dataset file, found by the checks of
``prefdata.format.checks`` in the order each relies on the last, the arrays' stored checksums
(``prefdata.format.digest``), and the warnings."""

from __future__ import annotations

import os

import h5py

from prefdata.common.errors import PrefDataError
from prefdata.format import digest
from prefdata.format.checks import (
    content_problems,
    identity_problems,
    link_problems,
    missing_groups,
    structure_problems,
)
from prefdata.format.read import check_dataset_path, from_hdf5, open_hdf5, size_problems
from prefdata.format.schema import decode_attr

WARNING = "warning: "


def is_error(problem: str) -> bool:
    """Problems that make a file invalid; the rest (no held-out episodes, no pairs) are warnings."""
    return not problem.startswith(WARNING)


def validate(path: str | os.PathLike) -> list[str]:
    """Every problem found in the file, as readable lines (warnings start with 'warning: ');
    the file is valid when none is an error."""
    check_dataset_path(path)
    try:
        f = open_hdf5(path)
    except PrefDataError as e:
        return [str(e)]
    try:
        with f:
            return _problems(f)
    except Exception as e:  # h5py finds a damaged chunk or metadata block only when it reads it
        if not (isinstance(e, OSError) or from_hdf5(e)):
            raise
        return [f"{path}: damaged data, the file is corrupt or was cut short ({type(e).__name__}: "
                f"{str(e).strip(chr(39))})"]


def _problems(f: h5py.File) -> list[str]:
    links = link_problems(f)
    if links:  # nothing more is read: every further check would follow them
        return links
    sizes = size_problems(f, f.filename)
    if sizes:  # nothing more is read: the first read would allocate what the shape claims
        return sizes
    attrs = {k: decode_attr(v) for k, v in f.attrs.items()}
    missing = missing_groups(f)
    problems = identity_problems(attrs) + missing
    if "heldout" not in f:
        problems.append(f"{WARNING}no /heldout group: learned rewards cannot be evaluated on held-out episodes")
    if missing or "segment_length" not in attrs:
        return problems
    structure = structure_problems(f, attrs)
    if structure:
        return problems + structure
    problems += content_problems(f)
    if not [p for p in problems if is_error(p)]:  # a file already invalid is not also reported as changed
        problems += digest.problems(f, WARNING)
    if f["pairs/seg"].shape[0] == 0 and "queries" not in f:
        problems.append(f"{WARNING}the dataset has no pairs (a pool only: label it with `prefdata generate --source`)")
    return problems
