"""The policy check's %BC cells (`reward-eval policy --keep-top F --temperature 0`): the actor-only
update beside the full IQL update that computed the same actor before it, in one run.

    python benchmarks/iql_cloning_speed.py [--updates 200] [--repeats 5] [--hidden 256,256]

At temperature 0 every advantage weight is exp(0) = 1 whatever the critics say, so
``IQLAgent.update`` trains the actor alone (``cloning``); before, the critics and the value network
were updated too and nothing read them. Both paths give the same actor bit for bit
(tests/test_iql.py); the run checks it again on its own batches. Three updates run alternately in
blocks, medians: the full update at temperature 3 (an IQL cell), the full update forced at
temperature 0 (a %BC cell before), and the actor-only update (a %BC cell now). One thread, walker's
sizes (obs 24, act 6), sampling from a 100 000-transition buffer included.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from iql_stacking_bound import ACT_DIM, OBS_DIM, parse, synthetic_buffer  # noqa: E402

from prefdata.common.machine import cpu_name  # noqa: E402
from prefdata.rl.buffer import ReplayBuffer  # noqa: E402
from prefdata.rl.iql import IQLAgent, IQLConfig  # noqa: E402


def seconds_per_update(agent: IQLAgent, buffer: ReplayBuffer, updates: int, rng: np.random.Generator) -> float:
    start = time.perf_counter()
    for _ in range(updates):
        agent.update(buffer.sample(agent.config.batch_size, rng))
    return (time.perf_counter() - start) / updates


def main() -> None:
    args = parse(__doc__.splitlines()[0])
    hidden = args.hidden
    rng = np.random.default_rng(0)
    obs_dim, act_dim = OBS_DIM, ACT_DIM
    buffer = synthetic_buffer(rng)
    iql = IQLAgent(obs_dim, act_dim, IQLConfig(hidden=hidden), seed=0)
    before = IQLAgent(obs_dim, act_dim, IQLConfig(hidden=hidden, temperature=0.0), seed=0)
    before.cloning = False
    now = IQLAgent(obs_dim, act_dim, IQLConfig(hidden=hidden, temperature=0.0), seed=0)
    for _ in range(3):  # the same batches to both %BC paths: their actors must stay equal
        batch = buffer.sample(256, rng)
        before.update(batch)
        now.update(batch)
    if not all(torch.equal(a, b) for a, b in zip([*before.actor.parameters(), before.log_std],
                                                  [*now.actor.parameters(), now.log_std])):
        raise SystemExit("the actor-only update's actor differs from the full update's at temperature 0")
    times: dict[str, list[float]] = {"iql": [], "before": [], "now": []}
    for agent in (iql, before, now):
        seconds_per_update(agent, buffer, 20, rng)
    for _ in range(args.repeats):
        for name, agent in (("iql", iql), ("before", before), ("now", now)):
            times[name].append(seconds_per_update(agent, buffer, args.updates, rng))
    m = {k: statistics.median(v) for k, v in times.items()}
    print(f"CPU: {cpu_name()}; torch {torch.__version__}, 1 thread; IQL {'x'.join(map(str, hidden))}, batch 256")
    print(f"IQL update (temperature 3): {1e3 * m['iql']:.2f} ms; %BC, full update (before): {1e3 * m['before']:.2f} ms; "
          f"%BC, actor only (now): {1e3 * m['now']:.2f} ms")
    print(f"ratio before / now: {m['before'] / m['now']:.2f}x; IQL / %BC now: {m['iql'] / m['now']:.2f}x")


if __name__ == "__main__":
    main()
