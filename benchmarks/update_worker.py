"""One SAC (or IQL) implementation held in a process of its own, timed on request: the worker that
``benchmarks/sac_speed.py --peers PYTHON`` starts for each contestant, pinned to one core.

    python benchmarks/update_worker.py KIND --hidden 128,128 --batch 256

KIND: ``ours`` (prefdata.rl's SAC), ``ours-compiled`` (the same with ``compile=True``: its two
gradient functions as inductor graphs), ``ours-iql`` (prefdata.rl's IQL), ``ours-iql-compiled``, ``sb3`` (Stable-Baselines3's
SAC), ``sbx`` (SB3's JAX port, one ``train(gradient_steps=1)`` call per update, as a loop with
``train_freq=1`` calls it) and ``sbx-fused`` (sbx with all of a block's updates in one jitted call,
``train(gradient_steps=N)``). The worker builds its agent and a replay buffer of 20 000 random
walker-sized transitions (obs 24, act 6), warms up (the JIT compiles here), prints ``ready``, then
answers each line ``N`` on stdin with the seconds that N updates took (sampling included) and
``quit`` by exiting. Only ``ours`` and ``ours-iql`` import this project, so the others run from a
side environment that has sbx and SB3 but not the toolkit.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

OBS_DIM, ACT_DIM, BUFFER = 24, 6, 20_000


def random_transitions(seed: int = 0):
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((BUFFER, OBS_DIM)).astype(np.float32), rng.uniform(-1, 1, (BUFFER, ACT_DIM)).astype(np.float32),
            rng.standard_normal(BUFFER).astype(np.float32), rng.standard_normal((BUFFER, OBS_DIM)).astype(np.float32))


def ours(hidden: tuple[int, ...], batch: int, iql: bool, compile: bool = False):
    import torch

    from prefdata.rl.buffer import ReplayBuffer

    torch.set_num_threads(1)
    if iql:
        from prefdata.rl.iql import IQLAgent, IQLConfig
        agent = IQLAgent(OBS_DIM, ACT_DIM, IQLConfig(hidden=hidden, batch_size=batch), compile=compile)
    else:
        from prefdata.rl.agent import SACAgent, SACConfig
        agent = SACAgent(OBS_DIM, ACT_DIM, SACConfig(hidden=hidden, batch_size=batch), compile=compile)
    buf = ReplayBuffer(BUFFER, OBS_DIM, ACT_DIM)
    for o, a, r, o2 in zip(*random_transitions()):
        buf.add(o, a, float(r), o2, False)
    rng = np.random.default_rng(1)

    def run(n: int) -> None:
        for _ in range(n):
            agent.update(buf.sample(batch, rng))
    return run


def sb3_like(kind: str, hidden: tuple[int, ...], batch: int):
    import gymnasium as gym

    class Walkerish(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        action_space = gym.spaces.Box(-1, 1, (ACT_DIM,), np.float32)

    if kind == "sb3":
        import torch
        from stable_baselines3 import SAC
        torch.set_num_threads(1)
        kwargs = {"device": "cpu"}
    else:
        from sbx import SAC
        kwargs = {}
    from stable_baselines3.common.logger import configure

    model = SAC("MlpPolicy", Walkerish(), batch_size=batch, learning_starts=0, buffer_size=BUFFER,
                policy_kwargs={"net_arch": list(hidden)}, seed=0, **kwargs)
    model.set_logger(configure(None, []))
    for o, a, r, o2 in zip(*random_transitions()):
        model.replay_buffer.add(o[None], o2[None], a[None], np.array([r]), np.zeros(1), [{}])
    if kind == "sbx-fused":
        return lambda n: model.train(gradient_steps=n, batch_size=batch)

    def run(n: int) -> None:
        for _ in range(n):
            model.train(gradient_steps=1, batch_size=batch)
    return run


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("kind", choices=("ours", "ours-compiled", "ours-iql", "ours-iql-compiled", "sb3", "sbx", "sbx-fused"))
    p.add_argument("--hidden", default="256,256")
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--warmup", type=int, default=50)
    p.add_argument("--block", type=int, default=300, help="the updates a request will ask for (sbx-fused compiles that size)")
    args = p.parse_args()
    hidden = tuple(int(w) for w in args.hidden.split(","))
    if args.kind.startswith("ours"):
        run = ours(hidden, args.batch, iql=args.kind.startswith("ours-iql"), compile=args.kind.endswith("compiled"))
    else:
        run = sb3_like(args.kind, hidden, args.batch)
    run(args.warmup)
    if args.kind == "sbx-fused":  # jit specialises on the number of steps: compile the timed size too
        run(args.block)
    print("ready", flush=True)
    for line in sys.stdin:
        if line.strip() == "quit":
            return
        n = int(line)
        start = time.perf_counter()
        run(n)
        print(f"{time.perf_counter() - start:.6f}", flush=True)


if __name__ == "__main__":
    main()
