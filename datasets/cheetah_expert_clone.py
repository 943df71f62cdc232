"""A diagnostic for the policy check on cheetah (docs/evaluation.md, "A check with resolution"): can
IQL's actor, as the check runs it, clone the expert at all? A pool of 50 episodes of the best zoo
snapshot alone (noise 0.1, as in the mixes), then IQL on a zero reward (behaviour cloning), 30k
updates, observations standardised. Not a grid: no pool mix holds the expert alone.

    python datasets/cheetah_expert_clone.py OUT_DIR

Writes OUT_DIR/cheetah-expert50.h5 and the policy run OUT_DIR/bc (its curve.csv and summary.json are
committed in docs/results/cheetah-expert-clone/).
"""

import subprocess
import sys
from pathlib import Path

from eval.policy import zoo_best
from prefdata.generate import GenerateConfig, generate
from prefdata.rollouts import SimulatorSource, zoo_dir
from prefdata.teachers import Annotator, parse_teacher


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    best = zoo_dir() / zoo_best("cheetah")[0]["file"]  # the best by return, as the score's reference
    source = SimulatorSource(env="cheetah", snapshots=[best], random=False)
    oracle = parse_teacher("oracle")
    data = out / "cheetah-expert50.h5"
    generate(source, GenerateConfig(n_pairs=50, annotators=[Annotator(oracle.name, oracle)], n_pool_episodes=50,
                                    n_heldout=2, seed=0), data)
    subprocess.run(["reward-eval", "policy", "--reward", "zero", "--dataset", str(data), "--out", str(out / "bc"),
                    "--steps", "30000", "--eval-every", "10000", "--eval-episodes", "10", "--normalize-obs"], check=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
