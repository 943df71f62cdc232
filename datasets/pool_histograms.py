"""Histograms of the default pool's segment returns, per task, for docs/pools.md.

    python datasets/pool_histograms.py ENV ...     (writes docs/figures/pools/ENV.png and ENV.json)

The pool is the one ``prefdata generate --env ENV`` builds with its defaults and seed 0 (the same
episodes, from the embedded zoo's mix), and the segments are its 2000 uniform segments of the
default length drawn as ``generate`` draws the queries of ``--n 1000`` (the same stream). Bars are
stacked by the behaviour that produced the segment's episode (a zoo snapshot with action noise, the
uniform-random policy, Meta-world's scripted expert), so a reader sees which part of the range each
behaviour covers.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from prefdata.generate import sample_segments, stream_seeds  # noqa: E402
from prefdata.rollouts import SimulatorSource  # noqa: E402

OUT = ROOT / "docs" / "figures" / "pools"


def histogram(env: str) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    source = SimulatorSource(env)
    s_pool, _, s_pairs, _ = stream_seeds(0)
    pool = source.episodes(source.default_pool_episodes, s_pool, "pool", progress=True)
    H = source.default_segment_length
    episode, start = sample_segments(pool, 2000, H, np.random.default_rng(s_pairs))
    returns = pool.reward[pool.segment_steps(episode, start, H)].sum(axis=1)
    behaviour = pool.source_policy[episode]
    names = sorted(set(behaviour), key=lambda b: float(np.mean(returns[behaviour == b])))
    bins = np.linspace(0.0, max(float(returns.max()), 1e-6), 41)
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.hist([returns[behaviour == b] for b in names], bins=bins, stacked=True, label=names)
    ax.set_xlabel(f"segment return (H = {H}, true reward)")
    ax.set_ylabel("segments")
    ax.set_title(f"{env}: the default pool's {len(returns)} uniform segments ({pool.n_episodes} episodes)")
    ax.legend(fontsize=6, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    OUT.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT / f"{env}.png", dpi=100)
    plt.close(fig)
    q = np.quantile(returns, [0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0])
    facts = {"env": env, "episodes": int(pool.n_episodes), "segments": int(len(returns)), "H": H,
             "quantiles_0_10_25_50_75_90_100": [round(float(x), 2) for x in q],
             "segments_by_behaviour": {b: int((behaviour == b).sum()) for b in names}}
    (OUT / f"{env}.json").write_text(json.dumps(facts, indent=1) + "\n")
    return facts


if __name__ == "__main__":
    for env in sys.argv[1:]:
        print(json.dumps(histogram(env)))
