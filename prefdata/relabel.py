"""``prefdata relabel``: the same queries under another teacher, on identical segments."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from prefdata.common.atomic import check_writable
from prefdata.common.errors import PrefDataError
from prefdata.format import PreferenceDataset, write_dataset
from prefdata.generate import annotator_attrs, label_segments, stream_seeds, teacher_name
from prefdata.teachers import Annotator


def query_segments(ds: PreferenceDataset) -> np.ndarray:
    """The dataset's queries as (Q, 2) segment indices, skipped ones included where the file
    keeps them (generated files store both segments of every query, in order)."""
    n_queries = ds.attrs.get("n_queries")
    n_seg = len(ds.segment_index[0])
    if n_queries is not None and n_seg == 2 * int(n_queries):
        return np.arange(n_seg, dtype=np.int64).reshape(-1, 2)
    return np.unique(ds.table.seg, axis=0)


def relabel(src: str | os.PathLike, out: str | os.PathLike, annotators: Sequence[Annotator], seed: int = 0,
            crowd_mode: str = "split", command: str = "", force: bool = False) -> Path:
    out = check_writable(out, force)
    if Path(src).resolve() == Path(out).resolve():
        raise PrefDataError("relabel: the output must be a different file from the input")
    with PreferenceDataset(src) as ds:
        if ds.attrs.get("has_true_reward") is False:
            raise PrefDataError(f"{src}: the dataset has no true rewards (imported from "
                                f"{ds.attrs.get('imported_from', 'another project')}), so a simulated teacher "
                                "has nothing to judge the segments by")
        queries = query_segments(ds)
        episode, start = ds.segment_index
        H = ds.segment_length
        pool = ds.pool
        # Re-index: queries become segments (2i, 2i + 1) of a fresh segment table.
        flat = queries.reshape(-1)
        seg_episode, seg_start = episode[flat], start[flat]
        T = int(ds.attrs["episode_length"])
        mean_return = ds.attrs.get("mean_return")
        s_teacher = stream_seeds(seed)[3]
        table, crowd, mean_return = label_segments(pool, seg_episode, seg_start, H, annotators, T,
                                                   np.random.default_rng(s_teacher), crowd_mode,
                                                   mean_return=mean_return, obs_keys=ds.attrs.get("obs_keys"))
        attrs = {k: v for k, v in ds.attrs.items()
                 if k not in ("format", "schema_version", "package_version", "obs_dim", "act_dim", "n_pairs",
                              "n_segments", "n_pool_episodes", "n_heldout_episodes")}
        attrs.update({
            "teacher": teacher_name(annotators), "annotators": annotator_attrs(annotators, crowd),
            "crowd_mode": crowd_mode, "n_queries": len(queries), "n_skipped": crowd.n_skipped,
            "mean_return": mean_return, "relabel_seed": seed, "relabelled_from": str(src),
            "relabelled_from_teacher": ds.attrs.get("teacher"),
            "command": command or "prefdata.relabel.relabel (Python API)",
        })
        heldout = ds.heldout if ds.has_heldout else None
        return write_dataset(out, pool, heldout, seg_episode, seg_start, table, attrs, force=force)
