"""Rollout speed: our collector (numpy policy, action noise, physics recording) against the raw
simulator replaying the same actions from the same seeds, on the same env in one process, and (on
walker and cheetah, which step without dm_control's named indexing: ``prefdata.envs._DirectStep``)
against our collector on dm_control's own step, the path before it, and on the direct step of before
2026-12-24 (through dm_control's ``Physics.step`` and ``rewards.tolerance``:
``_DirectStep.through_dm_control``); then the end-to-end wall time of
``prefdata generate --env walker --n 1000 --teacher mistake``.

    python benchmarks/rollout_speed.py [--envs walker,cheetah,quadruped,door-open] [--repeats 3]
                                       [--skip-generate] [--breakdown] [--json]

Runs are interleaved (ours, raw, ours, raw, ...) and medians reported: the machine is shared.
``--breakdown`` also times, per env, each piece of work the collector adds to a simulator step (the
policy's forward pass, the noise, the clip, the observation's flattening, the physics row), in
microseconds (the best of three timeit repeats): the budget a collector at 0.85 of the raw step has
is 0.18 of the raw step.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from prefdata.common.machine import cpu_name  # noqa: E402
from prefdata.envs import make_env  # noqa: E402
from prefdata.policy import load_snapshot  # noqa: E402
from prefdata.rollouts import collect, random_behaviour, snapshot_behaviour, zoo_snapshots  # noqa: E402


def raw_rate(env, episodes) -> float:
    """Steps/s of the bare simulator (dm_control's env.step or Meta-world's unwrapped step) replaying
    the actions our collector recorded from the same seeds, so both follow the same physics."""
    inner = env._env
    actions = [episodes.act[a:b].astype(np.float64 if env.spec.domain == "dmc" else np.float32)
               for a, b in zip(episodes.offsets[:-1], episodes.offsets[1:])]
    start = time.perf_counter()
    for seed, acts in zip(episodes.source_seed, actions):
        env.reset(int(seed))
        for a in acts:
            inner.step(a)
    return episodes.n_steps / (time.perf_counter() - start)


def ours(env, behaviour, n: int):
    """Steps/s of our collector (numpy policy, noise, physics recording) and the episodes it made."""
    start = time.perf_counter()
    episodes = collect(env, [behaviour], n, seed=0)
    return episodes.n_steps / (time.perf_counter() - start), episodes


def rollout_table(envs: list[str], repeats: int) -> list[dict]:
    rows = []
    for name in envs:
        env = make_env(name)
        snaps = zoo_snapshots(env.spec.name)
        behaviour = (snapshot_behaviour(load_snapshot(snaps[-1]), noise=0.1) if snaps
                     else random_behaviour(env.act_dim))
        episodes = 2 if env.spec.domain == "dmc" else 4
        before = previous = None
        if getattr(env, "_direct", None) is not None:
            before = make_env(name)
            before._direct = None  # the collector on dm_control's Environment.step
            previous = make_env(name)
            previous._direct.through_dm_control = True  # the direct step of before 2026-12-24
        raw, mine, old, prev = [], [], [], []
        for _ in range(repeats):
            rate, made = ours(env, behaviour, episodes)
            mine.append(rate)
            raw.append(raw_rate(env, made))
            if before is not None:
                rate_before, made_before = ours(before, behaviour, episodes)
                assert (made_before.obs.tobytes(), made_before.reward.tobytes()) == (made.obs.tobytes(), made.reward.tobytes()), \
                    "the direct step changed the episodes"
                old.append(rate_before)
            if previous is not None:
                rate_prev, made_prev = ours(previous, behaviour, episodes)
                assert made_prev.obs.tobytes() == made.obs.tobytes(), "the direct step changed the episodes"
                prev.append(rate_prev)
        r, o = float(np.median(raw)), float(np.median(mine))
        row = {"env": env.spec.name, "policy": behaviour.label, "raw_steps_per_s": round(r),
               "ours_steps_per_s": round(o), "ratio": round(o / r, 3)}
        if old:
            b = float(np.median(old))
            row |= {"ours_on_dm_control_step_per_s": round(b), "direct_vs_dm_control": round(o / b, 3)}
        if prev:
            q = float(np.median(prev))
            row |= {"ours_on_previous_direct_step_per_s": round(q), "direct_vs_previous": round(o / q, 3)}
        rows.append(row)
    return rows


def _pieces(name: str, n: int) -> dict:
    import timeit

    env = make_env(name)
    policy = load_snapshot(zoo_snapshots(env.spec.name)[-1])
    obs = env.reset(0)
    rng = np.random.default_rng(0)
    act = np.zeros((2, env.act_dim), np.float32)
    row = np.empty(env.physics_width)
    head = policy._head(obs)[:env.act_dim]
    names = {"policy": lambda: policy.act(obs), "noise": lambda: head + 0.1 * rng.standard_normal(env.act_dim),
             "clip": lambda: np.minimum(np.maximum(head, -1.0, out=act[0]), 1.0, out=act[0]),
             "physics row": lambda: env.physics_into(row), "step (ours, with the observation)": lambda: env.step(act[1]),
             "raw step": lambda: env._env.step(act[1])}
    times = {k: min(timeit.repeat(f, number=n, repeat=3)) / n * 1e6 for k, f in names.items()}
    return {"env": env.spec.name, **{k: round(v, 1) for k, v in times.items()}}


def breakdown(envs: list[str], n: int = 2000) -> list[dict]:
    """Microseconds per step of each piece of the collector's work, and of the raw simulator step."""
    return [_pieces(name, n) for name in envs]


def generate_time() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "walker.h5"
        cmd = [sys.executable, "-m", "prefdata.cli", "generate", "--env", "walker", "--n", "1000",
               "--teacher", "mistake", "--out", str(out), "--json"]
        start = time.perf_counter()
        result = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        wall = time.perf_counter() - start
        if result.returncode != 0:
            raise SystemExit(f"generate failed: {result.stderr}")
        info = json.loads(result.stdout)
        return {"command": "prefdata generate --env walker --n 1000 --teacher mistake", "wall_s": round(wall, 1),
                "n_pairs": info["n_pairs"], "corrupted_fraction": round(info["n_corrupted"] / info["n_pairs"], 3),
                "segment_length": info["segment_length"], "obs_dim": info["obs_dim"], "act_dim": info["act_dim"],
                "n_pool_episodes": info["n_pool_episodes"], "n_heldout_episodes": info["n_heldout_episodes"],
                "file_mb": round(out.stat().st_size / 2**20, 1)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", default="walker,cheetah,quadruped,door-open")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--skip-generate", action="store_true")
    p.add_argument("--breakdown", action="store_true")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    report: dict = {"cpu": cpu_name(), "rollouts": rollout_table(args.envs.split(","), args.repeats)}
    if args.breakdown:
        report["breakdown"] = breakdown(args.envs.split(","))
    if not args.skip_generate:
        report["generate"] = generate_time()
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(f"CPU: {report['cpu']}")
    print(f"{'env':<12} {'policy':<28} {'raw steps/s':>12} {'ours steps/s':>13} {'ratio':>6} "
          f"{'ours on dm_control step':>24} {'ratio':>6} {'ours on previous direct':>24} {'ratio':>6}")
    for r in report["rollouts"]:
        before = (f"{r['ours_on_dm_control_step_per_s']:>24} {r['direct_vs_dm_control']:>6}"
                  if "direct_vs_dm_control" in r else f"{'-':>24} {'-':>6}")
        before += (f" {r['ours_on_previous_direct_step_per_s']:>24} {r['direct_vs_previous']:>6}"
                   if "direct_vs_previous" in r else f" {'-':>24} {'-':>6}")
        print(f"{r['env']:<12} {r['policy']:<28} {r['raw_steps_per_s']:>12} {r['ours_steps_per_s']:>13} {r['ratio']:>6} "
              + before)
    for r in report.get("breakdown", []):
        print(f"{r['env']}: " + ", ".join(f"{k} {v} us" for k, v in r.items() if k != "env"))
    if "generate" in report:
        g = report["generate"]
        print(f"\n{g['command']}: {g['wall_s']} s wall; {g['n_pairs']} pairs, H={g['segment_length']}, "
              f"{g['corrupted_fraction']:.1%} corrupted, obs {g['obs_dim']}, act {g['act_dim']}, pool {g['n_pool_episodes']} + held-out "
              f"{g['n_heldout_episodes']} episodes, {g['file_mb']} MB")


if __name__ == "__main__":
    main()
