"""Inside a finished cheetah IQL run: its critics' and value network's numbers on the pool's
transitions, grouped by where the cheetah is (the expert's episodes; the other behaviours' steps
upright or on its back), beside what those steps earn (a diagnostic of the policy check on cheetah,
docs/evaluation.md).

    python datasets/cheetah_iql_values.py RUN

``RUN``: a finished `reward-eval policy` run on a cheetah dataset (or a sweep cell folder holding
one). Per group: transitions, the IQL reward per step (as the run scaled it), its discounted
return-to-go in the pool (gamma 0.99, cut at the episode's end: what the behaviour earned from
there), V(s), min(Q1, Q2)(s, a), the advantage A = Q - V, the mean advantage weight
min(exp(temperature A), 100), the share of weights at that clip, and the group's share of the whole
weight mass (where the actor's weighted regression spends its attention).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch

PITCH = 2
GAMMA = 0.99
CLIP = 100.0


def forward(state: dict[str, torch.Tensor], sizes: list[int], x: torch.Tensor) -> torch.Tensor:
    """A saved ``prefdata.rl.nets.StackedMLP`` (its first layer taking raw inputs) on ``x``: (n, B)."""
    from prefdata.rl.nets import StackedMLP

    net = StackedMLP(sizes, torch.Generator(), n=state["weight0"].shape[0])
    net.load_state_dict(state)
    return net.stacked(x).squeeze(-1)


def main(run: Path) -> None:
    import prefdata
    from bench.reports.policy_rescore import run_folder
    from eval.policy import pool_transitions, zoo_best
    from prefdata.rl.iql import load_offline_agent

    folder = run_folder(run)
    config = json.loads((folder / "config.json").read_text())["config"]
    agent = load_offline_agent(folder / "agent.safetensors")
    buffer = pool_transitions(config["dataset"], config["reward"], config["run"], config.get("reward_scale", "standardise"))
    n = buffer.size
    with prefdata.load(config["dataset"]) as ds:
        pool = ds.pool
        physics, offsets, source = pool.physics, np.asarray(pool.offsets), np.asarray(pool.source_policy)
    idx = np.asarray(buffer.source_index)[:n]
    episode = np.searchsorted(offsets, idx, side="right") - 1
    reward = buffer.reward[:n].astype(np.float64)
    togo = np.zeros(n)
    for e in np.unique(episode):  # kept transitions of an episode are consecutive, in order
        rows = np.flatnonzero(episode == e)
        acc = 0.0
        for j in rows[::-1]:
            acc = reward[j] + GAMMA * acc
            togo[j] = acc
    best = Path(zoo_best("cheetah")[0]["file"]).stem  # the pool labels a snapshot's episodes "<stem>+noise<x>"
    flipped = np.cos(physics[idx, PITCH]) < 0
    expert = np.array([str(label).split("+")[0] == best for label in source])[episode]
    groups = {"expert's episodes": expert, "others, upright": ~expert & ~flipped, "others, on its back": ~expert & flipped}
    obs = torch.from_numpy(buffer.obs[:n].astype(np.float32))
    act = torch.from_numpy(buffer.act[:n].astype(np.float32))
    hidden = [int(h) for h in agent["hidden"]]
    with torch.no_grad():
        q = forward(agent["critic"], [agent["obs_dim"] + agent["act_dim"], *hidden, 1], torch.cat([obs, act], -1))
        v = forward(agent["value"], [agent["obs_dim"], *hidden, 1], obs)[0].double().numpy()
    q = q.min(0).values.double().numpy()
    adv = q - v
    w = np.minimum(np.exp(float(config["temperature"]) * adv), CLIP)
    print(f"{folder}: reward {config['reward']} ({config.get('reward_scale', 'standardise')}), {n} transitions, "
          f"expert {best}")
    print(f"{'group':<22} {'n':>7} {'r/step':>7} {'to-go':>7} {'V':>7} {'Q':>7} {'A':>7} {'mean w':>7} {'at clip':>8} "
          f"{'w mass':>7}")
    for name, mask in groups.items():
        if not mask.any():
            continue
        print(f"{name:<22} {mask.sum():>7} {reward[mask].mean():7.3f} {togo[mask].mean():7.1f} {v[mask].mean():7.1f} "
              f"{q[mask].mean():7.1f} {adv[mask].mean():7.2f} {w[mask].mean():7.2f} {np.mean(w[mask] >= CLIP):8.1%} "
              f"{w[mask].sum() / w.sum():7.1%}")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
