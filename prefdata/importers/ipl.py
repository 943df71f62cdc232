"""IPL / CPL / WiseRL preference npz files (``num{N}[_q{L}]_{human|script}_{train|eval}.npz``).

Keys ``obs_1``, ``obs_2`` (B, L, d), ``action_1``, ``action_2`` (B, L, a) and ``label`` (B,) float,
P(second segment preferred) in {0, 0.5, 1}. The files carry no rewards: imported pairs get reward 0,
``oracle_label`` equal to the given label, ``corrupted`` all False and ``has_true_reward`` False.
Every segment becomes its own pool episode; there are no held-out episodes.
Export writes the same keys (float32 observations and actions, float64 labels = label[:, 1]).
"""

from __future__ import annotations

import re
import zipfile
import zlib
from collections.abc import Sequence
from pathlib import Path

import h5py
import numpy as np

from prefdata.common.atomic import atomic_path
from prefdata.common.errors import PrefDataError
from prefdata.format import PairTable, PreferenceDataset
from prefdata.importers.interface import (
    ImportConfig,
    Imported,
    Storage,
    human_annotator,
    imported_attrs,
    labels_from_p_second,
    segments_as_episodes,
)

KEYS = ("obs_1", "obs_2", "action_1", "action_2", "label")
_Q = re.compile(r"_q(\d+)")


def read_npz(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise PrefDataError(f"{path}: no such file")
    if not zipfile.is_zipfile(path):
        # np.load would call any non-zip file "pickled data", which misleads about text or HDF5 files.
        kind = "an HDF5 file" if h5py.is_hdf5(path) else "not a zip archive"
        raise PrefDataError(f"{path}: not an IPL npz file but {kind}; an IPL npz is a zip of obs_1, obs_2, "
                            "action_1, action_2 and label arrays")
    try:
        with np.load(path, allow_pickle=False) as f:
            missing = [k for k in KEYS if k not in f.files]
            if missing:
                raise PrefDataError(f"{path}: not an IPL preference file (missing {', '.join(missing)}; "
                                    f"expected {', '.join(KEYS)})")
            arrays = {k: f[k] for k in KEYS}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, NotImplementedError, zlib.error) as e:
        raise PrefDataError(f"{path}: not a readable npz file ({type(e).__name__}: {e})") from None
    B = len(arrays["label"])
    if B == 0:
        raise PrefDataError(f"{path}: the file holds 0 pairs; there is nothing to import")
    for k in ("obs_1", "obs_2", "action_1", "action_2"):
        if arrays[k].ndim != 3 or arrays[k].shape[0] != B:
            raise PrefDataError(f"{path}: {k} must be (B, L, dim) with B = {B} labels, got {arrays[k].shape}")
    if arrays["obs_1"].shape != arrays["obs_2"].shape or arrays["action_1"].shape != arrays["action_2"].shape:
        raise PrefDataError(f"{path}: obs_1/obs_2 or action_1/action_2 shapes differ")
    if arrays["obs_1"].shape[1] != arrays["action_1"].shape[1]:
        raise PrefDataError(f"{path}: observations have {arrays['obs_1'].shape[1]} steps per segment, "
                            f"actions {arrays['action_1'].shape[1]}")
    m = _Q.search(path.name)
    if m and int(m.group(1)) != arrays["obs_1"].shape[1]:
        raise PrefDataError(f"{path}: the name says query length {m.group(1)}, the arrays hold "
                            f"{arrays['obs_1'].shape[1]} steps")
    return arrays


class IPLStorage(Storage):
    name = "ipl"
    summary = "IPL / CPL npz (obs_1, obs_2, action_1, action_2, label = P(second)); export too"

    @classmethod
    def detect(cls, path: Path) -> bool:
        if not (path.is_file() and zipfile.is_zipfile(path)):
            return False
        try:
            with zipfile.ZipFile(path) as z:
                return {f"{k}.npy" for k in KEYS} <= set(z.namelist())
        except (zipfile.BadZipFile, OSError, ValueError, EOFError, NotImplementedError):
            return True  # a damaged zip: read_npz says what is wrong with it

    def read(self, sources: Sequence[str], config: ImportConfig) -> Imported:
        if not sources:
            raise PrefDataError("ipl: give at least one npz file")
        files = [read_npz(Path(s)) for s in sources]
        shapes = {(a["obs_1"].shape[1:], a["action_1"].shape[2]) for a in files}
        if len(shapes) > 1:
            raise PrefDataError(f"ipl: the files have different segment shapes {sorted(shapes)}")
        obs = np.concatenate([np.stack([a["obs_1"], a["obs_2"]], 1) for a in files])
        act = np.concatenate([np.stack([a["action_1"], a["action_2"]], 1) for a in files])
        label = np.concatenate([labels_from_p_second(a["label"], s) for a, s in zip(files, sources)])
        annotator = np.concatenate([np.full(len(a["label"]), k, np.int32) for k, a in enumerate(files)])
        annotators = [human_annotator(k, f"ipl:{Path(s).stem}", "script" if "script" in Path(s).name else "human", s)
                      for k, s in enumerate(sources)]
        n, _, L, _ = obs.shape
        names = [annotators[k]["name"] for k in annotator]
        pool = segments_as_episodes(obs, act, np.zeros((n, 2, L), np.float32), names)
        pairs = PairTable(seg=np.arange(2 * n).reshape(n, 2), label=label, oracle_label=label,
                          corrupted=np.zeros(n, bool), annotator=annotator)
        attrs = imported_attrs(self.name, Path(sources[0]).stem, L, L, annotators, sources, config,
                               has_true_reward=False, n_queries=n,
                               label_mapping="label = P(second preferred); y = (1 - label, label)")
        return Imported(pool=pool, heldout=None, seg_episode=np.arange(2 * n), seg_start=np.zeros(2 * n, np.int64),
                        pairs=pairs, attrs=attrs)

    def write(self, ds: PreferenceDataset, out: str, force: bool = False, progress: bool = False) -> str:
        """All pairs as one npz: obs_1, obs_2 (N, H, obs_dim) float32, action_1, action_2
        (N, H, act_dim) float32, label (N,) float64 = P(second preferred)."""
        if len(ds) == 0:
            raise PrefDataError(f"{ds.path}: the dataset has no pairs to export")
        p = ds.pair_arrays()
        with atomic_path(out, force=force) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, obs_1=p["obs"][:, 0], obs_2=p["obs"][:, 1], action_1=p["act"][:, 0],
                         action_2=p["act"][:, 1], label=p["label"][:, 1].astype(np.float64))
        return str(out)
