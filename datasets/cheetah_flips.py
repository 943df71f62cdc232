"""How often a cheetah is on its back: per behaviour of a dataset's pool, and for the final policies
of finished `reward-eval policy` runs (a diagnostic of the policy check on cheetah, docs/evaluation.md).

    python datasets/cheetah_flips.py --dataset D.h5 [--dataset ...] [--run RUN ...] [--episodes N]

Flipped: the torso's pitch (qpos[2], cheetah's ``rooty``) has a negative cosine, the cheetah upside
down. For a dataset, from the physics state its pool records every step; for a run (a run folder or
a sweep cell folder holding one), its final policy (deterministic) on ``N`` episodes of seeds
1000, 1001, ... (not the run's evaluation episodes).
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np

PITCH = 2
"""cheetah's qpos: rootx, rootz, rooty (the pitch), then the six joints."""


def pool_flips(path: str) -> dict[str, dict]:
    """{behaviour: {episodes, return mean/min/max, share of steps flipped}} of a dataset's pool."""
    import prefdata

    by: dict[str, list[tuple[float, float]]] = defaultdict(list)
    with prefdata.load(path) as ds:
        pool = ds.pool
        if pool.physics is None or pool.physics_layout.get("env") != "cheetah":
            raise SystemExit(f"{path}: not a cheetah pool with recorded physics")
        returns = pool.returns()
        for i in range(pool.n_episodes):
            a, b = pool.offsets[i], pool.offsets[i + 1]
            by[str(pool.source_policy[i])].append((float(returns[i]), float(np.mean(np.cos(pool.physics[a:b, PITCH]) < 0))))
    out = {}
    for name, rows in sorted(by.items(), key=lambda kv: np.mean([r[0] for r in kv[1]])):
        r = np.array(rows)
        out[name] = {"episodes": len(rows), "return_mean": float(r[:, 0].mean()), "return_min": float(r[:, 0].min()),
                     "return_max": float(r[:, 0].max()), "flipped": float(r[:, 1].mean())}
    return out


def policy_flips(run: Path, episodes: int) -> list[tuple[float, float]]:
    """(return, share of steps flipped) of the run's final policy on ``episodes`` episodes."""
    from bench.reports.policy_rescore import run_folder
    from prefdata.envs import make_env
    from prefdata.policy import load_snapshot

    folder = run_folder(run)
    policy = load_snapshot(folder / "policy.safetensors")
    env = make_env("cheetah")
    rows = []
    for seed in range(1000, 1000 + episodes):
        obs, total, flipped = env.reset(seed), 0.0, 0
        for _ in range(env.spec.episode_length):
            obs, reward, _ = env.step(policy.act(obs))
            total += reward
            flipped += int(np.cos(env.physics_state()[PITCH]) < 0)
        rows.append((total, flipped / env.spec.episode_length))
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", action="append", default=[])
    p.add_argument("--run", action="append", default=[], type=Path)
    p.add_argument("--episodes", type=int, default=6)
    args = p.parse_args()
    for path in args.dataset:
        print(path)
        for name, r in pool_flips(path).items():
            print(f"  {name:<32} {r['episodes']:>3} episodes, return {r['return_mean']:6.1f} "
                  f"({r['return_min']:.1f} to {r['return_max']:.1f}), flipped {r['flipped']:.0%} of the steps")
    for run in args.run:
        rows = policy_flips(run, args.episodes)
        print(f"{run}: " + ", ".join(f"return {ret:.0f}, flipped {f:.0%}" for ret, f in rows))


if __name__ == "__main__":
    main()
