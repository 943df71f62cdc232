"""``reward-eval policy``: what a learned reward does to a policy, offline. IQL
(``prefdata.rl.iql``) on the dataset's pool transitions with the reward model in place of the true
reward, evaluated on the simulator every ``eval_every`` updates.

Rewards: ``learned`` (the run's ensemble mean), ``true`` (the simulator's, stored in the dataset) or
``zero`` (behaviour cloning in disguise: the lower reference line). Learned and true rewards are
standardised over the pool's transitions (mean 0, std 1), so the temperature means the same for
both. Pool episodes end by their time limit on the nine tasks, so no transition is terminal; the
last step of each episode has no next observation and is left out.

Score: ``100 * (R - R_random) / (R_best - R_random)`` with R the deterministic policy's mean return
over ``eval_episodes`` fixed-seed episodes (success rate on Meta-world), R_best the best snapshot
of the task in the policy zoo (``prefdata/zoo/index.json``; the zoo card lists them) and R_random
the uniform-random policy on the same evaluation episodes. 100 is the zoo's best, 0 random.

Run folder::

    OUT/config.json, curve.csv (one row per evaluation), curve.png, summary.json, policy.safetensors
    OUT/checkpoint.safetensors   agent, optimisers, sampling RNG, curve (written at evaluations)
    OUT/.prefdata-run, INCOMPLETE

A killed run continues with ``--resume`` from its last evaluation, exactly as the uninterrupted run.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from prefdata.common.checkpoint import load_state, save_state
from prefdata.common.errors import PrefDataError
from prefdata.common.runfolder import RunFolder, read_json, settings_that_differ, write_json

KIND = "reward-eval-policy"
CONFIG, CURVE, CURVE_PNG, SUMMARY, CHECKPOINT, POLICY = (
    "config.json", "curve.csv", "curve.png", "summary.json", "checkpoint.safetensors", "policy.safetensors")
NOTE = "the run has not finished; rerun the same `reward-eval policy` command with --resume to continue it"
REWARDS = ("learned", "true", "zero")
CHECKPOINT_VERSION = 1
_MAY_CHANGE = {"steps", "pause_after", "out"}
CURVE_FIELDS = ("step", "return_mean", "return_std", "success_rate", "score", "q_loss", "v_loss", "actor_loss",
                "mean_weight", "wall_s")


@dataclass
class PolicyCheckConfig:
    """One offline policy check (``reward-eval policy --help``)."""

    dataset: str = ""
    """The dataset whose pool transitions IQL learns from (its env is the simulator evaluated on)."""
    run: str | None = None
    """A finished reward-train run (needed for --reward learned)."""
    reward: str = "learned"
    """learned (the run's ensemble mean), true (the simulator's) or zero (the reference lines)."""
    out: str = "runs/policy-check"
    """Run folder."""
    steps: int = 100_000
    """IQL updates in total."""
    eval_every: int = 10_000
    """Evaluate (and checkpoint) every this many updates, and at the end."""
    eval_episodes: int = 10
    """Deterministic evaluation episodes (fixed seeds) per evaluation."""
    seed: int = 0
    """Seed of the networks, the batch sampling and the evaluation episodes."""
    expectile: float = 0.7
    """IQL's expectile tau."""
    temperature: float = 3.0
    """IQL's advantage temperature beta."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of every network."""
    batch_size: int = 256
    """Transitions per update."""
    pause_after: int | None = None
    """Stop (with a checkpoint) after this many updates in this invocation; --resume goes on."""
    command: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        self.hidden = tuple(int(h) for h in self.hidden)
        if self.reward not in REWARDS:
            raise PrefDataError(f"--reward must be one of {', '.join(REWARDS)}, got {self.reward!r}")
        if self.reward == "learned" and not self.run:
            raise PrefDataError("--reward learned needs a reward-train run folder (RUN)")
        if self.reward != "learned" and self.run:
            raise PrefDataError(f"--reward {self.reward} takes no RUN: the reward is the dataset's {self.reward} one")
        if self.steps < 1 or self.eval_every < 1 or self.eval_episodes < 1:
            raise PrefDataError("--steps, --eval-every and --eval-episodes must be >= 1")

    def identity(self) -> dict:
        d = asdict(self)
        for k in (*_MAY_CHANGE, "command"):
            d.pop(k, None)
        d["hidden"] = list(self.hidden)
        return d


def zoo_reference(env: str) -> tuple[float, str]:
    """(R_best, what it is) for the score: the best zoo snapshot's return, or success rate on Meta-world."""
    from prefdata.envs import env_spec
    from prefdata.rollouts import zoo_dir

    spec = env_spec(env)
    index = json.loads((zoo_dir() / "index.json").read_text()).get(spec.name, [])
    if not index:
        raise PrefDataError(f"the policy zoo has no snapshot of {spec.name}, so the score has no reference")
    key = "eval_success" if spec.domain == "metaworld" else "eval_return"
    best = max(index, key=lambda s: s[key])
    return float(best[key]), f"zoo snapshot {best['file']} ({key} {best[key]:.3f})"


def score(value: float, random: float, best: float) -> float:
    return 100.0 * (value - random) / (best - random) if best != random else math.nan


def pool_transitions(dataset: str, reward: str, run: str | None):
    """A ``prefdata.rl.buffer.ReplayBuffer`` of every pool step that has a next step in its episode,
    its reward as chosen (standardised over the transitions unless zero)."""
    from prefdata.format import load
    from prefdata.rl.buffer import ReplayBuffer

    with load(dataset) as ds:
        pool = ds.pool
        obs, act, true_reward, offsets = pool.obs, pool.act, pool.reward, pool.offsets
    try:
        buffer = ReplayBuffer.from_episodes(obs, act, offsets)
    except PrefDataError:
        raise PrefDataError(f"{dataset}: the pool's episodes are one step long; IQL needs transitions") from None
    if reward != "zero":
        if reward == "true":
            raw = np.asarray(true_reward, np.float64)[buffer.source_index]
        else:
            import reward_learning

            assert run is not None  # PolicyCheckConfig requires it for 'learned'
            raw = np.asarray(reward_learning.load(run).predict(buffer.obs, buffer.act), np.float64)
        std = raw.std()
        buffer.reward[:] = ((raw - raw.mean()) / (std if std > 0 else 1.0)).astype(np.float32)
    return buffer


def _check_inputs(config: PolicyCheckConfig) -> dict:
    """Everything a user can get wrong, before any folder is touched: the dataset, its env, the run."""
    from prefdata.envs import env_spec
    from prefdata.format import load

    if not Path(config.dataset).is_file():
        raise PrefDataError(f"--dataset {config.dataset}: no such file")
    with load(config.dataset) as ds:
        attrs = {"env": ds.attrs.get("env"), "obs_dim": ds.obs_dim, "act_dim": ds.act_dim}
    try:
        spec = env_spec(str(attrs["env"]))
    except PrefDataError:
        raise PrefDataError(f"{config.dataset}: env {attrs['env']!r} is not a simulator task; the policy check "
                            "evaluates on the simulator") from None
    attrs["env"] = spec.name
    if config.run:
        import reward_learning

        model = reward_learning.load(config.run)
        if (model.obs_dim, model.act_dim) != (attrs["obs_dim"], attrs["act_dim"]):
            raise PrefDataError(f"{config.run}: the reward model takes obs {model.obs_dim} / act {model.act_dim}, "
                                f"{config.dataset} has {attrs['obs_dim']} / {attrs['act_dim']}")
    zoo_reference(spec.name)
    return attrs


def _open(out: Path, config: PolicyCheckConfig, resume: bool, force: bool) -> bool:
    folder = RunFolder(out, KIND, (CONFIG, CURVE, CURVE_PNG, CHECKPOINT, POLICY))
    if folder.open(resume, force, NOTE) == "fresh":
        return False
    old = read_json(out / CONFIG).get("identity", {}) if (out / CONFIG).exists() else {}
    diff = settings_that_differ(old, config.identity())
    if diff:
        raise PrefDataError(f"{out} was started with other settings ({', '.join(diff)} differ); resume with the "
                            "same options or use another --out")
    folder.mark_incomplete(NOTE)
    (out / SUMMARY).unlink(missing_ok=True)
    return (out / CHECKPOINT).exists()


def write_curve(out: Path, rows: list[dict], title: str) -> None:
    from prefdata.common.atomic import atomic_path

    with atomic_path(out / CURVE, force=True) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CURVE_FIELDS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([r["step"] for r in rows], [r["score"] for r in rows], marker="o")
    ax.axhline(0, color="grey", linestyle="--", label="random policy")
    ax.axhline(100, color="green", linestyle="--", label="best zoo snapshot")
    ax.set_xlabel("IQL updates")
    ax.set_ylabel("normalised score")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with atomic_path(out / CURVE_PNG, force=True) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)


def run_policy_check(config: PolicyCheckConfig, resume: bool = False, force: bool = False,
                     progress: bool = False) -> dict:
    """Run (or resume) the check in ``config.out``; returns the summary (``{"done": False}`` if paused)."""
    import torch
    from tqdm import tqdm

    from prefdata.envs import env_spec, make_env
    from prefdata.policy import NumpyPolicy, save_snapshot
    from prefdata.rl.evaluation import deterministic, evaluate
    from prefdata.rl.iql import IQLAgent, IQLConfig
    from prefdata.rollouts import random_behaviour

    attrs = _check_inputs(config)
    out = Path(config.out)
    restore = _open(out, config, resume, force)
    write_json(out / CONFIG, {"identity": config.identity(), "config": {**asdict(config), "hidden": list(config.hidden)},
                              "command": config.command})
    old_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        env = make_env(attrs["env"])
        metaworld = env_spec(attrs["env"]).domain == "metaworld"
        buffer = pool_transitions(config.dataset, config.reward, config.run)
        n = buffer.size
        iql = IQLConfig(hidden=config.hidden, batch_size=config.batch_size, expectile=config.expectile,
                        temperature=config.temperature, total_steps=config.steps)
        agent = IQLAgent(env.obs_dim, env.act_dim, iql, seed=config.seed)
        rng = np.random.default_rng(np.random.SeedSequence([config.seed, 4]))
        best, best_what = zoo_reference(attrs["env"])
        rows: list[dict] = []
        wall_before = 0.0
        if restore:
            state = load_state(out / CHECKPOINT)
            if not isinstance(state, dict) or state.get("version") != CHECKPOINT_VERSION:
                raise PrefDataError(f"{out / CHECKPOINT} is not a reward-eval policy checkpoint")
            agent.load_state_dict(state["agent"])
            rng.bit_generator.state = state["rng"]
            rows, random_stats, wall_before = list(state["curve"]), state["random"], float(state["wall_s"])
        else:
            random_stats, _ = evaluate(env, random_behaviour(env.act_dim), config.eval_episodes, config.seed)
        value_key = "success_rate" if metaworld else "return_mean"
        random_value = random_stats[value_key]
        started = time.perf_counter()
        start, stop = agent.n_updates, config.steps
        if config.pause_after is not None:
            stop = min(stop, start + config.pause_after)
        bar = tqdm(total=config.steps, initial=start, disable=not progress, unit="update", desc="iql")

        def policy() -> NumpyPolicy:
            return NumpyPolicy.from_arrays(f"iql-step{agent.n_updates}", agent.actor_arrays(), env.obs_dim, env.act_dim)

        def checkpoint(wall: float) -> None:
            save_state(out / CHECKPOINT, {"version": CHECKPOINT_VERSION, "agent": agent.state_dict(),
                                          "rng": rng.bit_generator.state, "curve": rows, "random": random_stats,
                                          "wall_s": wall})

        while agent.n_updates < stop:
            agent.update(buffer.sample(iql.batch_size, rng))
            bar.update(1)
            if agent.n_updates % config.eval_every == 0 or agent.n_updates == config.steps:
                p = policy()
                stats, _ = evaluate(env, deterministic(p.name, p.act), config.eval_episodes, config.seed)
                wall = wall_before + time.perf_counter() - started
                rows.append({"step": agent.n_updates, "return_mean": stats["return_mean"],
                             "return_std": stats["return_std"], "success_rate": stats["success_rate"],
                             "score": score(stats[value_key], random_value, best), **agent.metrics(),
                             "wall_s": round(wall, 1)})
                checkpoint(wall)
                write_curve(out, rows, f"{attrs['env']}: IQL, reward {config.reward}")
                bar.set_postfix(score=f"{rows[-1]['score']:.1f}")
        bar.close()
        if agent.n_updates < config.steps:
            if not rows or rows[-1]["step"] != agent.n_updates:  # a pause between evaluations: keep the state
                checkpoint(wall_before + time.perf_counter() - started)
            return {"done": False, "step": agent.n_updates, "out": str(out)}
        save_snapshot(out / POLICY, agent.actor_arrays(),
                      {"env": attrs["env"], "obs_dim": env.obs_dim, "act_dim": env.act_dim, "hidden": list(config.hidden),
                       "train_step": agent.n_updates, "seed": config.seed, "source": "reward-eval policy (IQL)",
                       "eval_return": rows[-1]["return_mean"], "eval_success": rows[-1]["success_rate"]})
        summary = {"done": True, "env": attrs["env"], "reward": config.reward, "run": config.run,
                   "dataset": config.dataset, "steps": agent.n_updates, "transitions": n,
                   "final_score": rows[-1]["score"], "best_score": max(r["score"] for r in rows),
                   "final_return": rows[-1]["return_mean"], "final_success": rows[-1]["success_rate"],
                   "reference": {"best": best, "best_source": best_what, "random": random_value,
                                 "random_source": f"uniform-random policy on the same {config.eval_episodes} episodes",
                                 "value": value_key},
                   "wall_s": rows[-1]["wall_s"], "outputs": [CURVE, CURVE_PNG, POLICY, CHECKPOINT]}
        RunFolder(out, KIND, ()).finish(summary)
        return summary
    finally:
        torch.set_num_threads(old_threads)


POLICY_KEYS = ("steps", "eval_every", "eval_episodes", "expectile", "temperature", "hidden", "batch_size")
"""What a grid's [policy] table may set (``reward-eval policy`` options; the rest is the cell's)."""


def policy_settings(table: dict) -> dict:
    """A grid's [policy] table checked and resolved (defaults filled in) for a cell's config."""
    unknown = sorted(set(table) - set(POLICY_KEYS))
    if unknown:
        raise PrefDataError(f"grid: [policy] does not know {', '.join(unknown)}; known: {', '.join(POLICY_KEYS)}")
    kw: dict[str, Any] = {k: (tuple(v) if k == "hidden" else v) for k, v in table.items()}
    probe = PolicyCheckConfig(**{"dataset": "-", "run": "-", **kw})
    return {k: (list(getattr(probe, k)) if k == "hidden" else getattr(probe, k)) for k in POLICY_KEYS}


def policy_metrics(dataset: str | os.PathLike, run_dir: str | os.PathLike, out: str | os.PathLike, settings: dict,
                   seed: int) -> dict[str, float]:
    """A sweep cell's downstream metric: the IQL score of its learned reward (``policy_score``, the
    final normalised score; ``policy_best_score``; ``policy_return``), resumed where a killed cell
    left it."""
    kw: dict[str, Any] = {k: (tuple(v) if k == "hidden" else v) for k, v in settings.items()}
    config = PolicyCheckConfig(**{"dataset": str(dataset), "run": str(run_dir), "out": str(out), "seed": seed, **kw})
    summary = run_policy_check(config, resume=Path(out).exists())
    return {"policy_score": float(summary["final_score"]), "policy_best_score": float(summary["best_score"]),
            "policy_return": float(summary["final_return"])}


def build_parser() -> argparse.ArgumentParser:
    from prefdata.common.cli import example, positive_int, seed_int

    p = argparse.ArgumentParser(
        prog="reward-eval policy",
        description="Train IQL offline on a dataset's pool transitions with a learned reward (or the true or a "
                    "zero reward, the reference lines) and evaluate the policy on the simulator: the normalised "
                    "score 100 (R - R_random) / (R_best - R_random), R_best from the policy zoo.",
        epilog=example("reward-eval policy runs/walker-mcp --dataset datasets/walker-mistake-n1000-seed0.h5 "
                       "--out runs/walker-mcp-iql"))
    p.add_argument("run", nargs="?", default=None, help="a reward-train run folder (for --reward learned)")
    p.add_argument("--dataset", required=True, help="the dataset whose pool IQL learns from")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder to write")
    p.add_argument("--reward", choices=REWARDS, default="learned", help="which reward IQL sees (default: %(default)s)")
    p.add_argument("--steps", type=positive_int, default=PolicyCheckConfig.steps,
                   help="IQL updates (default: %(default)s)")
    p.add_argument("--eval-every", type=positive_int, default=PolicyCheckConfig.eval_every,
                   help="updates between evaluations and checkpoints (default: %(default)s)")
    p.add_argument("--eval-episodes", type=positive_int, default=PolicyCheckConfig.eval_episodes,
                   help="evaluation episodes, fixed seeds (default: %(default)s)")
    p.add_argument("--seed", type=seed_int, default=0, help="seed (default: %(default)s)")
    p.add_argument("--expectile", type=float, default=PolicyCheckConfig.expectile, help="IQL's tau (default: %(default)s)")
    p.add_argument("--temperature", type=float, default=PolicyCheckConfig.temperature,
                   help="IQL's beta (default: %(default)s)")
    p.add_argument("--pause-after", type=positive_int, default=None, help=argparse.SUPPRESS)
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--force", action="store_true", help="replace the run in --out")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_policy)
    return p


def cmd_policy(args: argparse.Namespace) -> int:
    from prefdata.common.cli import print_json
    from prefdata.common.outputs import check_output_folder

    check_output_folder(args.out)
    config = PolicyCheckConfig(dataset=args.dataset, run=args.run, reward=args.reward, out=args.out, steps=args.steps,
                               eval_every=args.eval_every, eval_episodes=args.eval_episodes, seed=args.seed,
                               expectile=args.expectile, temperature=args.temperature, pause_after=args.pause_after,
                               command=" ".join(["reward-eval", *sys.argv[1:]]))
    summary = run_policy_check(config, resume=args.resume, force=args.force, progress=not args.json)
    if args.json:
        print_json(summary)
    elif not summary["done"]:
        print(f"paused at update {summary['step']}; continue with the same command and --resume")
    else:
        print(f"{summary['env']}, reward {summary['reward']}: score {summary['final_score']:.1f} "
              f"(return {summary['final_return']:.1f}, best score {summary['best_score']:.1f}) after "
              f"{summary['steps']} updates in {summary['wall_s']:.0f} s; outputs in {args.out}")
    return 0
