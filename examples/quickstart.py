"""The quick start in Python: a walker dataset from the policy zoo with a mistaken teacher, a reward
ensemble trained with and without MCP mixup, both evaluated on held-out episodes and compared.

    python examples/quickstart.py [--out runs/quickstart]

A small setting (200 labelled pairs, 64-wide members, 20 epochs) that gives a first result in about
a minute on one CPU core; the paper-size run is the README's `reward-train DATASET --mixup beta=8`.
"""

import argparse
from pathlib import Path

import eval
import reward_learning
from prefdata.generate import GenerateConfig, generate
from prefdata.sources import resolve
from prefdata.teachers import Annotator, parse_teacher

parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
parser.add_argument("--out", type=Path, default=Path("runs/quickstart"))
out = parser.parse_args().out

teacher = parse_teacher("mistake")  # B-Pref's mistaken teacher: 10% of the labels flipped
config = GenerateConfig(n_pairs=200, annotators=[Annotator(teacher.name, teacher)], n_pool_episodes=10, n_heldout=10)
dataset = generate(resolve("walker"), config, out / "walker-mistake.h5", force=True)

results = []
for mixup in ("none", "beta=8"):  # PEBBLE's reward learning, then MCP
    train = reward_learning.TrainConfig(hidden=64, epochs=20, mixup=mixup, seed=0)
    run = reward_learning.train(dataset, train, out / f"reward-{mixup}", force=True)
    results.append(eval.evaluate(run, dataset))
    print(f"{results[-1]['method']:>7}: Spearman {results[-1]['spearman_episode']:.3f}, "
          f"accuracy vs oracle {results[-1]['accuracy_oracle']:.3f}, ECE {results[-1]['ece']:.3f}")

paired = eval.compare_results(results)["paired"][0]["metrics"]  # MCP minus PEBBLE, same data and seed
print(f"MCP minus PEBBLE: Spearman {paired['spearman_episode']['mean']:+.3f}, ECE {paired['ece']['mean']:+.3f} "
      "(one seed: compare over seeds with reward-eval compare)")
