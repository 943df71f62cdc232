"""What a %BC cell of the policy check trained on: the pool's episodes its reward put in the top
fraction, and how many of them the expert's (a diagnostic of the cheetah check, docs/evaluation.md;
read after the grid ran, not part of its registered analysis).

    python datasets/policy_check_kept.py SWEEP [--learner NAME ...] [--present-only] [--json OUT]

SWEEP: a policy grid's sweep folder (``runs/sweeps/policy-check-cheetah``) whose [policy] table sets
``keep_top``. For every finished cell with a learned reward: the episodes %BC kept (the same
selection ``reward-eval policy --keep-top`` trains on, ``eval.policy.pool_transitions``), the share
of them from the pool's best behaviour (the one with the highest mean true return: the expert's
snapshot on the medium-replay+expert pools), the share that is also in the true reward's top
fraction, and the cell's policy score; then, over the cells, Spearman's rho of each share with the
score. Exploratory: no test of it was registered before the grid ran. Run it from the folder the
sweep ran in: a cell's summary names its dataset by the path the sweep gave it. A finished cell whose
policy or reward run is not on this machine (the grid ran across machines, and ``reward-sweep adopt``
took up its record alone) is refused before any pool is read, or with ``--present-only`` left out and
named.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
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


def finished_runs(sweep: Path, learners: list[str] | None) -> tuple[list[tuple[dict, Path, dict]], list[str]]:
    """The finished learned-reward cells of ``sweep`` whose policy runs are here (record, folder,
    summary), and the labels of those whose runs are not (checked before any pool is read)."""
    from eval.results_log import done_records

    if not (sweep / "results.jsonl").is_file():
        raise ValueError(f"{sweep}: no results.jsonl (give a sweep folder)")
    here, absent = [], []
    for _, r in done_records([sweep / "results.jsonl"], None):
        learner = r["axes"].get("learner")
        if learner in ("true", "zero") or (learners and learner not in learners):
            continue
        found = sorted(sweep.glob(f"cells/*-{str(r['key'])[:12]}"))
        summary = found[0] / "work" / "policy" / "summary.json" if len(found) == 1 else None
        run = json.loads(summary.read_text()) if summary is not None and summary.is_file() else {}
        if run.get("run") and Path(run["run"]).is_dir():  # the policy run and the reward run it read
            here.append((r, found[0], run))
        else:
            absent.append(str(r.get("label")))
    return here, absent


def _f(v: object) -> str:
    return f"{v:.3f}" if isinstance(v, (int, float)) and math.isfinite(v) else "-"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("sweep", type=Path)
    p.add_argument("--json", type=Path, default=None, help="also write the rows here")
    p.add_argument("--learner", action="append", default=None, help="only these learners (repeatable)")
    p.add_argument("--present-only", action="store_true",
                   help="read the finished cells whose runs are here and name the others, instead of refusing")
    args = p.parse_args(argv)
    try:
        cells, absent = finished_runs(args.sweep, args.learner)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if absent and not args.present_only:
        print(f"error: {len(absent)} of {len(cells) + len(absent)} finished cells of {args.sweep} have no policy run "
              f"here (first: {absent[0]}; a cell `reward-sweep adopt` took up from a log has its record alone); "
              "--present-only reads the others", file=sys.stderr)
        return 2
    if absent:
        print(f"{len(absent)} finished cells left out, their runs not here: {', '.join(absent)}")
    rows, true_top, behaviours = [], {}, {}
    for r, cell, summary in cells:
        learner = r["axes"].get("learner")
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
