"""Preference Transformer human labels (``human_label/<env>/``).

Three pickles without extension per folder: ``indices_num{N}[_q{L}]`` and ``indices_2_num{N}[_q{L}]``
(start indices of the first and second segments) and ``label_human`` (a list of 0 / 1 / -1).
As PT's loader: sorted names give (indices_2, indices, label_human); when the index arrays are
longer than the label list, the LAST len(labels) indices are used. The query length comes from
``_q{L}`` in the names, else --query-length, else 100 (PT's D4RL setting).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.importers.d4rl import read_d4rl
from prefdata.importers.indexed import LabelGroup, check_query_length, import_indexed, split_sources
from prefdata.importers.interface import ImportConfig, Imported, Storage, labels_from_ints
from prefdata.importers.safe_pickle import safe_load

PT_DEFAULT_QUERY_LENGTH = 100
_Q = re.compile(r"_q(\d+)")


def pt_files(paths: Sequence[Path]) -> list[tuple[Path, Path, Path]]:
    """(indices, indices_2, label_human) triples: one per folder given, or one from loose files."""
    folders = [p for p in paths if p.is_dir()]
    loose = [p for p in paths if not p.is_dir()]
    groups = [sorted(f for f in d.iterdir() if f.is_file()) for d in folders]
    if loose:
        groups.append(sorted(loose))
    triples = []
    for files in groups:
        first = [f for f in files if f.name.startswith("indices_num")]
        second = [f for f in files if f.name.startswith("indices_2_")]
        labels = [f for f in files if f.name.startswith("label_human")]
        where = files[0].parent if files else "the given files"
        if not (len(first) == len(second) == len(labels) == 1):
            raise PrefDataError(f"pt: {where} must hold exactly one indices_num*, one indices_2_num* and one "
                                f"label_human file; found {len(first)}, {len(second)}, {len(labels)}")
        triples.append((first[0], second[0], labels[0]))
    return triples


def read_group(first: Path, second: Path, labels_path: Path) -> tuple[LabelGroup, int | None]:
    """One folder's labels; returns the group and the query length its names give (or None)."""
    start1 = _indices(first)
    start2 = _indices(second)
    raw_labels = safe_load(labels_path)
    label = labels_from_ints(np.asarray(raw_labels), str(labels_path))
    if len(start1) != len(start2):
        raise PrefDataError(f"{first} has {len(start1)} indices but {second} has {len(start2)}")
    if len(start1) < len(label):
        raise PrefDataError(f"{labels_path} has {len(label)} labels but {first} only {len(start1)} indices")
    n = len(label)
    lengths = {int(m.group(1)) for f in (first, second) for m in [_Q.search(f.name)] if m}
    if len(lengths) > 1:
        raise PrefDataError(f"pt: {first.name} and {second.name} name different query lengths")
    group = LabelGroup(name=f"pt-human:{labels_path.parent.name}", kind="human",
                       files=[str(first), str(second), str(labels_path)], index_files=(str(first), str(second)),
                       start1=start1[len(start1) - n:], start2=start2[len(start2) - n:], label=label)
    return group, lengths.pop() if lengths else None


def _indices(path: Path) -> np.ndarray:
    value = np.asarray(safe_load(path))
    if value.ndim != 1 or value.dtype.kind not in "iu":
        raise PrefDataError(f"{path}: expected a 1-d integer array of start indices, got {value.dtype} {value.shape}")
    return value.astype(np.int64)


class PTStorage(Storage):
    name = "pt"
    summary = "Preference Transformer human_label/<env>/ pickles + the D4RL dataset they index into"

    def read(self, sources: Sequence[str], config: ImportConfig) -> Imported:
        d4rl_path, label_paths = split_sources(sources, self.name)
        groups, lengths = [], set()
        for triple in pt_files(label_paths):
            group, length = read_group(*triple)
            groups.append(group)
            lengths.add(length)
        named = {q for q in lengths if q is not None}
        if len(named) > 1:
            raise PrefDataError(f"pt: the label folders name different query lengths {sorted(named)}")
        H = check_query_length(self.name, named.pop() if named else None, config.query_length,
                               PT_DEFAULT_QUERY_LENGTH, groups[0].files)
        return import_indexed(self.name, read_d4rl(d4rl_path), groups, H, sources, config)
