"""``prefdata info``: a dataset's summary, for people and (with --json) for scripts."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from prefdata.common.cli import print_json
from prefdata.format import PreferenceDataset, load

_CHUNK = 1 << 17


def segment_returns(ds: PreferenceDataset) -> np.ndarray:
    """(M,) float32 true return of every stored segment, gathered ``_CHUNK`` segments at a time so that
    the (M, H) step indices of 20M segments (4 GB) never exist at once."""
    n = len(ds.segment_index[0])
    out = np.empty(n, np.float32)
    for a in range(0, n, _CHUNK):
        seg = np.arange(a, min(n, a + _CHUNK))
        out[a:a + _CHUNK] = ds.pool.reward[ds.segment_steps(seg)].sum(axis=1)
    return out


def returns_by_source(pool) -> dict:
    """Per source policy of the pool's episodes: how many, and the quantiles 0/25/50/75/100 % of
    their true returns (rounded), so a reader sees how the pool spans bad to good behaviour."""
    returns = pool.returns()
    out = {}
    for name in dict.fromkeys(str(p) for p in pool.source_policy):  # first-seen order
        r = returns[np.asarray(pool.source_policy).astype(str) == name]
        out[name] = {"episodes": int(len(r)), "quantiles": np.quantile(r, [0, 0.25, 0.5, 0.75, 1]).round(2).tolist()}
    return out


def summarize(ds: PreferenceDataset) -> dict:
    t = ds.table
    equal = np.isclose(t.label[:, 1], 0.5)
    pool = ds.pool
    seg_returns = segment_returns(ds)
    out = {
        "path": str(ds.path),
        "schema_version": ds.attrs.get("schema_version"),
        "env": ds.attrs.get("env"),
        "env_id": ds.attrs.get("env_id"),
        "teacher": ds.attrs.get("teacher"),
        "n_pairs": len(ds),
        "n_skipped": int(ds.attrs.get("n_skipped", 0)),
        "n_equal": int(equal.sum()),
        "n_corrupted": int(t.corrupted.sum()),
        "n_disagree_oracle": int(np.sum(~equal & (np.argmax(t.label, 1) != np.argmax(t.oracle_label, 1)))),
        "n_annotators": len(ds.attrs.get("annotators") or []),
        "segment_length": ds.segment_length,
        "episode_length": ds.attrs.get("episode_length"),
        "obs_dim": ds.obs_dim,
        "act_dim": ds.act_dim,
        "n_pool_episodes": pool.n_episodes,
        "n_heldout_episodes": ds.heldout.n_episodes if ds.has_heldout else 0,
        "pool_return_mean": float(pool.returns().mean()),
        "pool_return_by_source": returns_by_source(pool),
        "segment_return_quantiles": (np.quantile(seg_returns, [0, 0.25, 0.5, 0.75, 1]).round(4).tolist()
                                     if seg_returns.size else []),
        "has_success": pool.success is not None,
        "has_physics": pool.physics is not None,
        "seed": ds.attrs.get("seed"),
        "command": ds.attrs.get("command"),
        "package_version": ds.attrs.get("package_version"),
    }
    return out


def format_summary(info: dict) -> str:
    width = max(len(k) for k in info)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in info.items())


def report_written(path: Path, as_json: bool) -> int:
    """What a command that wrote a dataset prints: its summary (as JSON with ``as_json``). Returns 0."""
    with load(path) as ds:
        info = summarize(ds)
    if as_json:
        print_json(info)
    else:
        print(f"wrote {path}")
        print(format_summary(info))
    return 0
