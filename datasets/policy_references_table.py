"""The offline policy check's reference table (docs/evaluation.md) from the runs' summaries.

    python datasets/policy_references_table.py [DIR]     (default: docs/results/policy)

One row per run folder DIR/walker-{true,zero,oracle-rm}-sN (summary.json of `reward-eval policy`),
then per seed the learned reward's final score as a share of the true reward's, and the means.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

LABELS = {"true": "true (`--reward true`)", "zero": "zero (`--reward zero`, behaviour cloning of the mix)",
          "oracle-rm": "learned from 1000 oracle pairs (`reward-train --seed N`)"}


def main(folder: Path) -> None:
    runs = {}
    for summary in sorted(folder.glob("*/summary.json")):
        m = re.fullmatch(r"(\w+)-(true|zero|oracle-rm)-s(\d+)", summary.parent.name)
        if m:
            runs[(m.group(2), int(m.group(3)))] = json.loads(summary.read_text())
    print("| reward IQL sees | seed | final score (return) | best score | wall |")
    print("|---|---:|---:|---:|---:|")
    for (kind, seed), s in sorted(runs.items(), key=lambda kv: (list(LABELS).index(kv[0][0]), kv[0][1])):
        print(f"| {LABELS[kind]} | {seed} | {s['final_score']:.1f} ({s['final_return']:.0f}) | {s['best_score']:.1f} | "
              f"{s['wall_s']:.0f} s |")
    print()
    for kind in LABELS:
        finals = [s["final_score"] for (k, _), s in runs.items() if k == kind]
        if finals:
            print(f"- {kind}: mean final score {sum(finals) / len(finals):.1f} over {len(finals)} seed(s)")
    shares = [(seed, runs[("oracle-rm", seed)]["final_score"] / runs[("true", seed)]["final_score"])
              for (k, seed) in runs if k == "oracle-rm" and ("true", seed) in runs]
    for seed, share in sorted(shares):
        print(f"- seed {seed}: the oracle-pair reward keeps {100 * share:.1f}% of the true reward's final score")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("docs/results/policy"))
