"""Would stacking the IQL agents of a seed's rewards into one model pay on this CPU? An upper bound.

    python benchmarks/iql_stacking_bound.py [--k 4] [--updates 200] [--repeats 5] [--hidden 256,256]

K agents trained side by side do K times the FLOPs of one. A stacked model does them in batched
products of K slices; the cheapest way to do K times the FLOPs of an update is one agent on a batch
K times as large (K x fewer, K x larger kernels, nothing per slice). So the time of one update at
batch 256 K against K updates at batch 256 bounds what stacking can save: if the large batch is not
faster, neither is a stack. Both run here on one thread, alternating, medians; walker's sizes (obs 24,
act 6), sampling from a 100 000-transition buffer included (a stack samples once for its K agents:
the large batch samples K x as many rows, an upper bound on that cost too).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from prefdata.common.machine import cpu_name  # noqa: E402
from prefdata.rl.buffer import ReplayBuffer  # noqa: E402
from prefdata.rl.iql import IQLAgent, IQLConfig  # noqa: E402


def rate(agent: IQLAgent, buffer: ReplayBuffer, batch: int, updates: int, rng: np.random.Generator) -> float:
    """Seconds per update."""
    start = time.perf_counter()
    for _ in range(updates):
        agent.update(buffer.sample(batch, rng))
    return (time.perf_counter() - start) / updates


OBS_DIM, ACT_DIM = 24, 6
"""Walker's sizes."""


def parse(description: str, **extra: int) -> argparse.Namespace:
    """--updates, --repeats, --hidden (and ``extra`` integer options); one torch thread from here on."""
    p = argparse.ArgumentParser(description=description)
    for name, default in extra.items():
        p.add_argument(f"--{name}", type=int, default=default)
    p.add_argument("--updates", type=int, default=200)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--hidden", default="256,256")
    args = p.parse_args()
    args.hidden = tuple(int(h) for h in args.hidden.split(","))
    torch.set_num_threads(1)
    return args


def synthetic_buffer(rng: np.random.Generator, n: int = 100_000) -> ReplayBuffer:
    """``n`` random transitions of walker's sizes with random rewards."""
    obs = rng.standard_normal((n + 1, OBS_DIM)).astype(np.float32)
    act = rng.uniform(-1, 1, (n + 1, ACT_DIM)).astype(np.float32)
    return ReplayBuffer.from_episodes(obs, act, np.array([0, n + 1]), rng.standard_normal(n + 1).astype(np.float32))


def main() -> None:
    args = parse(__doc__.splitlines()[0], k=4)
    hidden = args.hidden
    rng = np.random.default_rng(0)
    obs_dim, act_dim = OBS_DIM, ACT_DIM
    buffer = synthetic_buffer(rng)
    one = IQLAgent(obs_dim, act_dim, IQLConfig(hidden=hidden, batch_size=256), seed=0)
    big = IQLAgent(obs_dim, act_dim, IQLConfig(hidden=hidden, batch_size=256 * args.k), seed=0)
    rate(one, buffer, 256, 20, rng)
    rate(big, buffer, 256 * args.k, 5, rng)
    separate, stacked = [], []
    for _ in range(args.repeats):
        separate.append(args.k * rate(one, buffer, 256, args.updates, rng))
        stacked.append(rate(big, buffer, 256 * args.k, max(1, args.updates // args.k), rng))
    s, b = statistics.median(separate), statistics.median(stacked)
    print(f"CPU: {cpu_name()}; torch {torch.__version__}, 1 thread; IQL {'x'.join(map(str, hidden))}")
    print(f"{args.k} updates at batch 256: {1e3 * s:.1f} ms; one update at batch {256 * args.k}: {1e3 * b:.1f} ms; "
          f"bound on what stacking {args.k} agents saves: {s / b:.2f}x")


if __name__ == "__main__":
    main()
