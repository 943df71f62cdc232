"""What one step of an online run costs on this machine, one thread: SAC updates at three sizes, a
walker environment step with the actor, the learned reward of one transition, and one reward-update
step (128 pairs of 50 steps) at hidden 128 and 256. The figures quoted in docs/pebble.md.

    PYTHONPATH=. python benchmarks/pebble_speed.py
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import torch

from prefdata.envs import make_env
from prefdata.rl.agent import SACAgent, sac_preset
from prefdata.rl.buffer import ReplayBuffer
from reward_learning.mixup import parse_mixup
from reward_learning.online.reward_update import LearnedReward
from reward_learning.trainer import TrainConfig


def main() -> None:
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(5000, 24, 6)
    for _ in range(5000):
        buf.add(rng.normal(size=24), rng.uniform(-1, 1, 6), 0.1, rng.normal(size=24), False)
    for name, hidden, batch in (("tiny", (64, 64), 64), ("small", (128, 128), 128), ("cpu", (256, 256), 256)):
        agent = SACAgent(24, 6, replace(sac_preset("small"), hidden=hidden, batch_size=batch))
        for _ in range(20):
            agent.update(buf.sample(batch, rng))
        t, n = time.perf_counter(), 200
        for _ in range(n):
            agent.update(buf.sample(batch, rng))
        print(f"SAC {name:5s} {hidden} batch {batch}: {n / (time.perf_counter() - t):7.1f} updates/s")
    env = make_env("walker")
    obs = env.reset(1)
    agent = SACAgent(24, 6, sac_preset("small"))
    t = time.perf_counter()
    for _ in range(1000):
        obs, _, _ = env.step(agent.act(obs))
    print(f"walker step + actor: {(time.perf_counter() - t):.3f} ms/step")
    S = 20000
    obs = rng.normal(size=(S, 24)).astype(np.float32)
    act = rng.uniform(-1, 1, (S, 6)).astype(np.float32)
    start = rng.integers(0, S - 50, (128, 2))
    label = np.eye(2, dtype=np.float32)[rng.integers(0, 2, 128)]
    for hidden in (128, 256):
        reward = LearnedReward.fresh(24, 6, TrainConfig(hidden=hidden, epochs=3, val_fraction=0.0), parse_mixup("none"),
                                     np.random.SeedSequence(0))
        t = time.perf_counter()
        update = reward.update(obs, act, start, label, 50)
        per_step = (time.perf_counter() - t) / update["steps"]
        t = time.perf_counter()
        for i in range(500):
            reward.step_reward(obs[i], act[i])
        one = (time.perf_counter() - t) / 500
        print(f"reward 3 x ({hidden} x 3): update step {per_step:.3f} s (128 pairs, H = 50); one transition {one * 1e6:.0f} us")


if __name__ == "__main__":
    main()
