"""Learning is unchanged: ``prefdata train-policy`` with the zoo's preset, the baseline commit's SAC
against this tree's, on the same seeds; a table of final and best returns and a curve.

    python benchmarks/sac_learning.py [--env walker] [--steps 60000] [--seeds 0,1,2] [--workers 2]
                                      [--baseline REV] [--runs runs/sac-learning] [--figure PNG]

Each run is an ordinary train-policy run folder under ``--runs`` (``baseline-seedS``, ``ours-seedS``);
rerunning the script resumes unfinished runs and skips finished ones. The baseline is the tree of
``--baseline`` extracted with ``git archive`` and run from there (same interpreter, same packages).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
BASELINE_REV = "27a4ff3"


def baseline_tree(rev: str, runs: Path) -> Path:
    tree = runs / f"tree-{rev}"
    if not (tree / "prefdata").is_dir():
        tree.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    return tree


def run_one(name: str, tree: Path, out: Path, args) -> dict:
    if (out / "summary.json").exists():
        return json.loads((out / "summary.json").read_text())
    cmd = [sys.executable, "-m", "prefdata.cli", "train-policy", "--env", args.env, "--sac", "small",
           "--steps", str(args.steps), "--seed", str(out.name.rsplit("seed", 1)[1]), "--snapshots", str(args.snapshots),
           "--eval-episodes", str(args.eval_episodes), "--out", str(out.resolve()), "--json"]
    if (out / "config.json").exists():
        cmd.append("--resume")
    start = time.perf_counter()
    subprocess.run(cmd, cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)}, check=True, capture_output=True)
    print(f"{name}: {time.perf_counter() - start:.0f} s", flush=True)
    return json.loads((out / "summary.json").read_text())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="walker")
    p.add_argument("--steps", type=int, default=60_000)
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--snapshots", type=int, default=13)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--baseline", default=BASELINE_REV)
    p.add_argument("--runs", default="runs/sac-learning")
    p.add_argument("--figure", default=None, help="PNG of the curves (default: none)")
    args = p.parse_args()
    runs = Path(args.runs)
    runs.mkdir(parents=True, exist_ok=True)
    trees = {"baseline": baseline_tree(args.baseline, runs), "ours": ROOT}
    seeds = [int(s) for s in args.seeds.split(",")]
    jobs = [(f"{name}-seed{s}", trees[name], runs / f"{name}-seed{s}") for s in seeds for name in ("baseline", "ours")]
    with ThreadPoolExecutor(args.workers) as pool:
        list(pool.map(lambda j: run_one(*j, args), jobs))
    curves: dict[str, list[tuple[list[int], list[float]]]] = {"baseline": [], "ours": []}
    rows = []
    for name in ("baseline", "ours"):
        for s in seeds:
            snaps = json.loads((runs / f"{name}-seed{s}" / "snapshots.json").read_text())
            steps = [x["train_step"] for x in snaps]
            ret = [x["eval_return"] for x in snaps]
            curves[name].append((steps, ret))
            rows.append((name, s, ret[-1], max(ret)))
    print(f"\n{args.env}, --sac small, {args.steps} steps, {args.eval_episodes} evaluation episodes per snapshot")
    print("| code | seed | final return | best return |\n|---|---|---|---|")
    for name, s, final, best in rows:
        print(f"| {name} | {s} | {final:.1f} | {best:.1f} |")
    finals = {n: [r[2] for r in rows if r[0] == n] for n in ("baseline", "ours")}
    for a, b in (("ours", "baseline"), ("baseline", "ours")):
        lo, hi = min(finals[b]), max(finals[b])
        inside = [lo <= f <= hi for f in finals[a]]
        print(f"{a}'s final returns inside {b}'s seed range [{lo:.1f}, {hi:.1f}]: {sum(inside)} of {len(inside)}")
    print(f"means: baseline {np.mean(finals['baseline']):.1f} +- {np.std(finals['baseline']):.1f}, "
          f"ours {np.mean(finals['ours']):.1f} +- {np.std(finals['ours']):.1f}")
    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        for k, (name, label) in enumerate((("baseline", f"baseline {args.baseline}"), ("ours", "prefdata.rl"))):
            for i, (steps, ret) in enumerate(curves[name]):
                ax.plot(steps, ret, color=f"C{k}", alpha=0.8, label=label if i == 0 else None)
        ax.set_xlabel("environment steps")
        ax.set_ylabel(f"evaluation return ({args.eval_episodes} episodes)")
        ax.set_title(f"{args.env}: SAC (--sac small), {len(seeds)} seeds each")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.figure, dpi=100)
        print(args.figure)


if __name__ == "__main__":
    main()
