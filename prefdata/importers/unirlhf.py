"""Uni-RLHF (Clean-Offline-RLHF) label files.

Per labelled set three pickled ndarrays named ``{kind}_domain_{d}_env_{e}_num_{N}_len_{L}_{uuid}.pkl``
with kind ``human_label`` (crowdsourced, int 0 / 1 / -1) or ``fake_label`` (scripted, float (N, 2)
one-hot rows, [0.5, 0.5] for ties), plus ``indices_1_...`` and ``indices_2_...`` (start indices into
the ``qlearning_dataset`` view). Files sharing the part after the kind form one set; every set
becomes one annotator, so crowd and scripted labels of the same queries sit side by side.
Uni-RLHF pairs label i with indices i, so all three files must have the same length.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.format import check_labels
from prefdata.importers.d4rl import read_d4rl
from prefdata.importers.indexed import LabelGroup, check_query_length, import_indexed, split_sources
from prefdata.importers.interface import ImportConfig, Imported, Storage, labels_from_ints
from prefdata.importers.safe_pickle import safe_load

_NAME = re.compile(r"^(human_label|fake_label|indices_1|indices_2)_(domain_.+_env_(.+)_num_\d+_len_(\d+)_.+\.pkl)$")
_KINDS = {"human_label": "human", "fake_label": "scripted"}


def unirlhf_sets(paths: Sequence[Path]) -> dict[str, dict[str, Path]]:
    """Files grouped by their shared suffix: {suffix: {"human_label" | "fake_label", "indices_1", "indices_2": path}}."""
    files = [f for p in paths for f in (sorted(p.iterdir()) if p.is_dir() else [p]) if f.is_file()]
    sets: dict[str, dict[str, Path]] = {}
    for f in files:
        m = _NAME.match(f.name)
        if m is None:
            if not any(p.is_dir() for p in paths):
                raise PrefDataError(f"uni-rlhf: {f} is not named like a Uni-RLHF label or index file "
                                    "({human_label|fake_label|indices_1|indices_2}_domain_..._len_L_UUID.pkl)")
            continue
        sets.setdefault(m.group(2), {})[m.group(1)] = f
    labelled = {k: v for k, v in sets.items() if "human_label" in v or "fake_label" in v}
    if not labelled:
        raise PrefDataError(f"uni-rlhf: no human_label_* or fake_label_* file among {', '.join(map(str, paths))}")
    for suffix, group in labelled.items():
        for key in ("indices_1", "indices_2"):
            if key not in group:
                raise PrefDataError(f"uni-rlhf: {key}_{suffix} is missing (needed by the label file "
                                    f"{next(iter(group.values()))})")
        if "human_label" in group and "fake_label" in group:
            raise PrefDataError(f"uni-rlhf: both human_label_{suffix} and fake_label_{suffix}; give one")
    return labelled


def read_set(suffix: str, files: dict[str, Path]) -> tuple[LabelGroup, str, int]:
    """One labelled set; returns it with the env and query length its file names give."""
    kind = "human_label" if "human_label" in files else "fake_label"
    label_path = files[kind]
    raw = np.asarray(safe_load(label_path))
    if kind == "human_label":
        label = labels_from_ints(raw, str(label_path))
    else:
        if raw.ndim != 2 or raw.shape[1] != 2:
            raise PrefDataError(f"{label_path}: scripted labels must be (N, 2) rows, got {raw.shape}")
        label = raw.astype(np.float32)
        try:
            check_labels(label, str(label_path))
        except PrefDataError as e:
            raise PrefDataError(f"{label_path}: {e}") from None
    starts = []
    for key in ("indices_1", "indices_2"):
        value = np.asarray(safe_load(files[key]))
        if value.ndim != 1 or value.dtype.kind not in "iu":
            raise PrefDataError(f"{files[key]}: expected a 1-d integer array, got {value.dtype} {value.shape}")
        starts.append(value.astype(np.int64))
    uuid = suffix[:-4].rsplit("_", 1)[-1]
    group = LabelGroup(name=f"uni-rlhf-{_KINDS[kind]}:{uuid}", kind=_KINDS[kind],
                       files=[str(label_path), str(files["indices_1"]), str(files["indices_2"])],
                       index_files=(str(files["indices_1"]), str(files["indices_2"])),
                       start1=starts[0], start2=starts[1], label=label)
    m = _NAME.match(label_path.name)
    assert m is not None  # the files were found by this pattern
    return group, m.group(3), int(m.group(4))


class UniRLHFStorage(Storage):
    name = "uni-rlhf"
    summary = "Uni-RLHF crowdsourced (human_label_*) or scripted (fake_label_*) labels + their D4RL dataset"

    def read(self, sources: Sequence[str], config: ImportConfig) -> Imported:
        d4rl_path, label_paths = split_sources(sources, self.name)
        groups, envs, lengths = [], set(), set()
        for suffix, files in sorted(unirlhf_sets(label_paths).items()):
            group, env, length = read_set(suffix, files)
            groups.append(group)
            envs.add(env)
            lengths.add(length)
        if len(envs) > 1:
            raise PrefDataError(f"uni-rlhf: the label sets are for different envs {sorted(envs)}; they cannot index "
                                "into one dataset")
        if len(lengths) > 1:
            raise PrefDataError(f"uni-rlhf: the label sets have different query lengths {sorted(lengths)}")
        H = check_query_length(self.name, lengths.pop(), config.query_length, None, groups[0].files)
        return import_indexed(self.name, read_d4rl(d4rl_path), groups, H, sources, config)
