"""What a %BC cell of the policy check trained on: the pool's episodes its reward put in the top
fraction, and how many of them the expert's (a diagnostic of the cheetah check, docs/evaluation.md;
read after the grid ran, not part of its registered analysis).

    python datasets/policy_check_kept.py SWEEP [--learner NAME ...] [--json OUT]

SWEEP: a policy grid's sweep folder (``runs/sweeps/policy-check-cheetah``) whose [policy] table sets
``keep_top``. For every finished cell with a learned reward: the episodes %BC kept (the same
selection ``reward-eval policy --keep-top`` trains on, ``eval.policy.pool_transitions``), the share
of them from the pool's best behaviour (the one with the highest mean true return: the expert's
snapshot on the medium-replay+expert pools), the share that is also in the true reward's top
fraction, and the cell's policy score; then, over the cells, Spearman's rho of each share with the
score. Exploratory: no test of it was registered before the grid ran. Run it from the folder the
sweep ran in: a cell's summary names its dataset by the path the sweep gave it.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

SCORE = "policy_score_last3"


def kept_episodes(dataset: str, reward: str, run: str | None, keep_top: float) -> np.ndarray:
    """The pool episodes (indices) whose transitions %BC trains on, from the training code itself."""
    import prefdata
    from eval.policy import pool_transitions

    buffer = pool_transitions(dataset, reward, run, keep_top=keep_top)
    with prefdata.load(dataset) as ds:
        offsets = np.asarray(ds.pool.offsets)
    return np.unique(np.searchsorted(offsets, np.asarray(buffer.source_index), side="right") - 1)


def best_behaviour(dataset: str) -> tuple[str, np.ndarray]:
    """The pool's behaviour with the highest mean true episode return, and each episode's behaviour."""
    import prefdata

    with prefdata.load(dataset) as ds:
        names = np.array([str(x) for x in ds.pool.source_policy])
        returns = ds.pool.returns()
    means = {n: float(returns[names == n].mean()) for n in set(names)}
    return max(means, key=lambda n: means[n]), names


def _f(v: object) -> str:
    return f"{v:.3f}" if isinstance(v, (int, float)) and math.isfinite(v) else "-"


def main(argv: list[str] | None = None) -> int:
    from eval.results_log import done_records

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("sweep", type=Path)
    p.add_argument("--json", type=Path, default=None, help="also write the rows here")
    p.add_argument("--learner", action="append", default=None, help="only these learners (repeatable)")
    args = p.parse_args(argv)
    rows, true_top, behaviours = [], {}, {}
    for _, r in done_records([args.sweep / "results.jsonl"], None):
        learner = r["axes"].get("learner")
        if learner in ("true", "zero") or (args.learner and learner not in args.learner):
            continue
        cell = next(args.sweep.glob(f"cells/*-{r['key'][:12]}"))
        summary = json.loads((cell / "work" / "policy" / "summary.json").read_text())
        dataset, top = summary["dataset"], float(summary.get("keep_top", 1.0))
        if dataset not in true_top:
            true_top[dataset] = set(kept_episodes(dataset, "true", None, top).tolist())
            behaviours[dataset] = best_behaviour(dataset)
        kept = kept_episodes(dataset, "learned", summary["run"], top)
        if "episodes_kept" in summary and len(kept) != summary["episodes_kept"]:
            raise SystemExit(f"{cell}: {len(kept)} episodes selected here, {summary['episodes_kept']} when it trained")
        best, names = behaviours[dataset]
        rows.append({"learner": learner, "seed": r["axes"]["seed"], "score": r["metrics"][SCORE],
                     "kept": len(kept), "expert_share": float(np.mean(names[kept] == best)),
                     "true_top_share": len(true_top[dataset] & set(kept.tolist())) / max(1, len(kept)),
                     "spearman_episode": r["metrics"].get("spearman_episode"),
                     "spearman_q4": r["metrics"].get("spearman_q4")})
    rows.sort(key=lambda x: (x["learner"], x["seed"]))
    print("| learner | seed | episodes kept | expert's share | in the true top | spearman_episode | spearman_q4 | score |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for x in rows:
        print(f"| {x['learner']} | {x['seed']} | {x['kept']} | {x['expert_share']:.2f} | {x['true_top_share']:.2f} | "
              f"{_f(x['spearman_episode'])} | {_f(x['spearman_q4'])} | {x['score']:.1f} |")
    if len(rows) >= 3:
        from scipy.stats import spearmanr

        score = [x["score"] for x in rows]
        for key in ("expert_share", "true_top_share", "spearman_episode", "spearman_q4"):
            values = [x[key] if isinstance(x[key], (int, float)) else math.nan for x in rows]
            rho = spearmanr(values, score).statistic
            print(f"rho({key}, score) over {len(rows)} cells: {rho:.2f}" if math.isfinite(rho) else
                  f"rho({key}, score): not defined (a constant column)")
    if args.json is not None:
        args.json.write_text(json.dumps({"sweep": str(args.sweep), "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
