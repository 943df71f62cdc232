"""``reward-eval policy``: what a learned reward does to a policy, offline. IQL
(``prefdata.rl.iql``) on the dataset's pool transitions with the reward model in place of the true
reward, evaluated on the simulator every ``eval_every`` updates.

Rewards: ``learned`` (the run's ensemble mean), ``true`` (the simulator's, stored in the dataset) or
``zero`` (behaviour cloning in disguise: the lower reference line). Learned and true rewards are
standardised over the pool's transitions (mean 0, std 1), so the temperature means the same for
both; ``--reward-scale return-range`` scales them as IQL's paper and CORL do on locomotion instead
(times 1000 over the range of the pool's episode returns). ``--keep-top F`` trains on the pool's
best episodes alone (the top fraction F by their return under the chosen reward); with
``--temperature 0`` every advantage weight is 1 and the actor is behaviour cloning of them, D4RL's
and CORL's %BC (10% BC at F = 0.1), and only the actor is trained (``--train-critics``: the critics
too, for a fine-tuning start). Pool episodes end by their time limit on the nine tasks, so no
transition is terminal; the last step of each episode has no next observation and is left out.

Score: ``100 * (R - R_random) / (R_best - R_random)`` with R the deterministic policy's mean return
over ``eval_episodes`` fixed-seed episodes (success rate on Meta-world), R_best the best snapshot
of the task in the policy zoo (``prefdata/zoo/index.json``; the zoo card lists them) and R_random
the uniform-random policy on the same evaluation episodes. 100 is the zoo's best, 0 random. The
summary gives the final score, the best, and the mean of the last ``LAST`` evaluations (an IQL
policy's score swings between evaluations: the mean is the steadier verdict).

Run folder::

    OUT/config.json, curve.csv (one row per evaluation), curve.png, summary.json, policy.safetensors
    OUT/agent.safetensors        the final actor, log-std, twin critics (and targets) and value network on
                                 raw observations: what `pebble-finetune --init-policy OUT` starts from
    OUT/checkpoint.safetensors   agent, optimisers, sampling RNG, curve (written at evaluations)
    OUT/.prefdata-run, INCOMPLETE

A killed run continues with ``--resume`` from its last evaluation, exactly as the uninterrupted run:
``PolicyCheck`` fills in the steps of the run pattern every training command shares (``prefdata.rl.run``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from prefdata.common.checkpoint import check_tree
from prefdata.common.errors import PrefDataError
from prefdata.rl.run import TrainingRun, torch_threads

KIND = "reward-eval-policy"
CONFIG, CURVE, CURVE_PNG, CHECKPOINT, POLICY, AGENT = (
    "config.json", "curve.csv", "curve.png", "checkpoint.safetensors", "policy.safetensors", "agent.safetensors")
NOTE = "the run has not finished; rerun the same `reward-eval policy` command with --resume to continue it"
REWARDS = ("learned", "true", "zero")
REWARD_SCALES = ("standardise", "return-range")
CHECKPOINT_VERSION = 1
_MAY_CHANGE = {"steps", "pause_after", "out"}
LAST = 3
"""Evaluations the summary's ``last_score`` averages (the final one and the two before it)."""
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
    compile: bool = False
    """Run the agent's gradient functions as torch.compile (inductor) graphs: about 1.2x the updates a second
    where the update is overhead-bound (docs/performance.md), after 15-60 s of compilation; the same
    arithmetic rounded differently, so not an eager run's bits (the same command still gives the same
    bytes on the same machine)."""
    normalize_obs: bool = False
    """Standardise the pool's observations (mean and std per dimension over its transitions, the std
    plus 1e-3, as CORL's IQL does) for every network; the evaluated and saved actor takes raw
    observations (the standardisation folded into its first layer)."""
    reward_scale: str = "standardise"
    """How the learned or true reward is scaled for IQL: ``standardise`` (mean 0, std 1 over the pool's
    transitions) or ``return-range`` (IQL's and CORL's locomotion setting: multiplied by 1000 over
    the range of the pool's episode returns under that reward, not shifted)."""
    final_episodes: int = 0
    """Also run the final policy on this many evaluation episodes (the first ``eval_episodes`` of them
    are the last evaluation's), for a final score with less evaluation noise: ``final_score_many`` in
    the summary, scored against the same references (0: off)."""
    keep_top: float = 1.0
    """Train on the pool's best episodes alone: the top fraction by their return under the chosen
    reward (over the steps kept as transitions), ties at the threshold kept, so a zero reward keeps
    every episode; the reward is then scaled over the kept transitions. With ``temperature`` 0 this
    is %BC (D4RL, CORL: 0.1 is 10% BC). 1: the whole pool."""
    train_critics: bool = False
    """At ``temperature`` 0 the actor reads no critic, so the critics and the value network are not
    trained (the actor is the same either way, bit for bit in eager mode); on: train them anyway, as IQL on the
    kept transitions, for a fine-tuning start (``pebble-finetune --init-policy``) that wants them."""
    command: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        self.hidden = tuple(int(h) for h in self.hidden)
        if self.final_episodes and self.final_episodes < self.eval_episodes:
            raise PrefDataError(f"--final-episodes must be 0 (off) or at least --eval-episodes ({self.eval_episodes}), "
                                f"got {self.final_episodes}")
        if self.reward_scale not in REWARD_SCALES:
            raise PrefDataError(f"--reward-scale must be one of {', '.join(REWARD_SCALES)}, got {self.reward_scale!r}")
        if self.reward not in REWARDS:
            raise PrefDataError(f"--reward must be one of {', '.join(REWARDS)}, got {self.reward!r}")
        if self.reward == "learned" and not self.run:
            raise PrefDataError("--reward learned needs a reward-train run folder (RUN)")
        if self.reward != "learned" and self.run:
            raise PrefDataError(f"--reward {self.reward} takes no RUN: the reward is the dataset's {self.reward} one")
        if self.steps < 1 or self.eval_every < 1 or self.eval_episodes < 1:
            raise PrefDataError("--steps, --eval-every and --eval-episodes must be >= 1")
        if not 0 < self.expectile < 1:
            raise PrefDataError(f"--expectile must lie in (0, 1), got {self.expectile}")
        if not self.temperature >= 0:
            raise PrefDataError(f"--temperature must be >= 0 (0: behaviour cloning), got {self.temperature}")
        if isinstance(self.keep_top, bool) or not isinstance(self.keep_top, (int, float)) or not 0 < self.keep_top <= 1:
            raise PrefDataError(f"--keep-top must be a number in (0, 1], got {self.keep_top!r}")
        if self.train_critics and self.temperature != 0:
            raise PrefDataError("--train-critics needs --temperature 0 (at any other temperature the critics are "
                                "trained anyway)")

    def identity(self) -> dict:
        d = asdict(self)
        for k in (*_MAY_CHANGE, "command"):
            d.pop(k, None)
        for option in OPTIONAL_POLICY_KEYS:  # off, a run's identity is what it was before the option existed
            if getattr(self, option) == PolicyCheckConfig.__dataclass_fields__[option].default:
                d.pop(option)
        d["hidden"] = list(self.hidden)
        return d


def zoo_best(env: str) -> tuple[dict, str]:
    """The zoo index's entry of the task's best snapshot (by return, success rate on Meta-world) and
    the key it was ranked by."""
    from prefdata.envs import env_spec
    from prefdata.rollouts import zoo_dir

    spec = env_spec(env)
    index = json.loads((zoo_dir() / "index.json").read_text()).get(spec.name, [])
    if not index:
        raise PrefDataError(f"the policy zoo has no snapshot of {spec.name}, so the score has no reference")
    key = "eval_success" if spec.domain == "metaworld" else "eval_return"
    return max(index, key=lambda s: s[key]), key


def zoo_reference(env: str) -> tuple[float, str]:
    """(R_best, what it is) for the score: the best zoo snapshot's return, or success rate on Meta-world."""
    best, key = zoo_best(env)
    return float(best[key]), f"zoo snapshot {best['file']} ({key} {best[key]:.3f})"


def score(value: float, random: float, best: float) -> float:
    return 100.0 * (value - random) / (best - random) if best != random else math.nan


def pool_transitions(dataset: str, reward: str, run: str | None, scale: str = "standardise",
                     keep_top: float = 1.0):
    """A ``prefdata.rl.buffer.ReplayBuffer`` of every pool step that has a next step in its episode,
    its reward as chosen, scaled by ``scale`` unless zero (``PolicyCheckConfig.reward_scale``; the
    return range is taken over the transitions kept, each episode's last step left out as from the
    buffer); with ``keep_top`` below 1, only the episodes whose return under that reward is among
    the top fraction (``PolicyCheckConfig.keep_top``), the scaling taken over them."""
    from prefdata.format import load
    from prefdata.rl.buffer import ReplayBuffer, top_episode_mask

    with load(dataset) as ds:
        pool = ds.pool
        obs, act, true_reward, offsets = pool.obs, pool.act, pool.reward, pool.offsets
    try:
        buffer = ReplayBuffer.from_episodes(obs, act, offsets)
    except PrefDataError:
        raise PrefDataError(f"{dataset}: the pool's episodes are one step long; IQL needs transitions") from None
    episode = np.searchsorted(np.asarray(offsets), np.asarray(buffer.source_index), side="right") - 1
    raw = np.zeros(buffer.size)
    if reward == "true":
        raw = np.asarray(true_reward, np.float64)[buffer.source_index]
    elif reward == "learned":
        import reward_learning

        assert run is not None  # PolicyCheckConfig requires it for 'learned'
        raw = np.asarray(reward_learning.load(run).predict(buffer.obs, buffer.act), np.float64)
    if keep_top < 1:
        mask = top_episode_mask(buffer, offsets, raw, keep_top, str(run or dataset))
        buffer, raw, episode = buffer.select(mask), raw[mask], episode[mask]
    if reward != "zero":
        if scale == "return-range":
            returns = np.bincount(episode, weights=raw, minlength=len(offsets) - 1)[np.unique(episode)]
            span = float(returns.max() - returns.min())
            buffer.reward[:] = (raw * (1000.0 / span if span > 0 else 1.0)).astype(np.float32)
        else:
            std = raw.std()
            buffer.reward[:] = ((raw - raw.mean()) / (std if std > 0 else 1.0)).astype(np.float32)
    return buffer


def standardise_obs(buffer, eps: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Standardise a buffer's observations and next observations in place with the mean and std
    (plus ``eps``) of its observations; returns (mean, std) in float64."""
    obs = buffer.obs[:buffer.size].astype(np.float64)
    mean, std = obs.mean(0), obs.std(0) + eps
    for a in (buffer.obs, buffer.next_obs):
        a[:buffer.size] = ((a[:buffer.size] - mean) / std).astype(np.float32)
    return mean, std


def fold_standardisation(arrays: dict[str, np.ndarray], mean: np.ndarray, std: np.ndarray) -> dict[str, np.ndarray]:
    """An actor snapshot's arrays that take raw observations from those of an actor trained on
    ``(obs - mean) / std`` (``prefdata.rl.iql.fold_actor_input``)."""
    from prefdata.rl.iql import fold_actor_input

    return fold_actor_input(arrays, mean, std)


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


class PolicyCheck(TrainingRun):
    """One check on the shared run pattern (``prefdata.rl.run``): a unit is one IQL update, an
    evaluation (with its checkpoint) every ``eval_every`` updates and at the end."""

    kind, files, note, checkpoint_version = KIND, (CONFIG, CURVE, CURVE_PNG, CHECKPOINT, POLICY, AGENT), NOTE, \
        CHECKPOINT_VERSION
    restart = "start the check over with --force"
    unit = "update"

    def __init__(self, config: PolicyCheckConfig, env: str, progress: bool = False):
        from prefdata.envs import env_spec, make_env
        from prefdata.rl.iql import IQLAgent, IQLConfig

        super().__init__(config.out, total=config.steps, eval_every=config.eval_every,
                         checkpoint_every=config.eval_every, pause_after=config.pause_after, progress=progress,
                         title="iql")
        self.config, self.env_name = config, env
        self.env = make_env(env)
        self.value_key = "success_rate" if env_spec(env).domain == "metaworld" else "return_mean"
        self.buffer = pool_transitions(config.dataset, config.reward, config.run, config.reward_scale, config.keep_top)
        self.obs_stats = standardise_obs(self.buffer) if config.normalize_obs else None
        self.iql = IQLConfig(hidden=config.hidden, batch_size=config.batch_size, expectile=config.expectile,
                             temperature=config.temperature, total_steps=config.steps)
        self.agent = IQLAgent(self.env.obs_dim, self.env.act_dim, self.iql, seed=config.seed, compile=config.compile,
                              train_critics=config.train_critics)
        self.rng = np.random.default_rng(np.random.SeedSequence([config.seed, 4]))
        self.best, self.best_source = zoo_reference(env)
        self.rows: list[dict] = []
        self.random_stats: dict = {}

    @property
    def position(self) -> int:
        return self.agent.n_updates

    def advance(self) -> None:
        self.agent.update(self.buffer.sample(self.iql.batch_size, self.rng))

    def start(self) -> None:
        from prefdata.rl.evaluation import evaluate
        from prefdata.rollouts import random_behaviour

        self.random_stats, _ = evaluate(self.env, random_behaviour(self.env.act_dim), self.config.eval_episodes,
                                        self.config.seed)

    def evaluated(self) -> bool:
        return bool(self.rows) and self.rows[-1]["step"] == self.agent.n_updates

    def checkpoint_due(self) -> bool:
        """At every evaluation (a pause between two writes one too)."""
        return self.evaluated()

    def evaluate(self) -> None:
        """The deterministic policy on the simulator: a row of the curve, scored against the references."""
        n = self.agent.n_updates
        stats = self.evaluate_policy(self.config.eval_episodes)
        self.rows.append({"step": n, "return_mean": stats["return_mean"], "return_std": stats["return_std"],
                          "success_rate": stats["success_rate"],
                          "score": score(stats[self.value_key], self.random_stats[self.value_key], self.best),
                          **self.agent.metrics(), "wall_s": round(self.wall_s(), 1)})
        write_curve(self.folder.path, self.rows, f"{self.env_name}: IQL, reward {self.config.reward}")
        self.show(score=f"{self.rows[-1]['score']:.1f}")

    def actor_arrays(self) -> dict[str, np.ndarray]:
        """The actor as it acts on raw observations: with ``normalize_obs``, the first layer
        ``W (x - m) / s + b`` rewritten as ``(W / s) x + (b - (W / s) m)``."""
        arrays = self.agent.actor_arrays()
        return arrays if self.obs_stats is None else fold_standardisation(arrays, *self.obs_stats)

    def state(self) -> dict:
        return {"agent": self.agent.state_dict(), "rng": self.rng.bit_generator.state, "curve": self.rows,
                "random": self.random_stats}

    def restore(self, state: dict, source: Path) -> None:
        check_tree(state, {"agent": dict, "rng": dict, "curve": list, "random": dict}, source)
        self.agent.load_state_dict(state["agent"])
        self.rng.bit_generator.state = state["rng"]
        self.rows, self.random_stats = list(state["curve"]), state["random"]

    def config_json(self) -> dict:
        c = self.config
        return {"identity": c.identity(), "config": {**asdict(c), "hidden": list(c.hidden)}, "command": c.command}

    def summarize(self) -> dict:
        """The final policy's snapshot; the summary with the score's references."""
        from prefdata.common.checkpoint import save_state
        from prefdata.policy import save_snapshot
        from prefdata.rl.iql import offline_agent_state

        c, last = self.config, self.rows[-1]
        save_snapshot(self.folder / POLICY, self.actor_arrays(),
                      {"env": self.env_name, "obs_dim": self.env.obs_dim, "act_dim": self.env.act_dim,
                       "hidden": list(c.hidden), "train_step": self.agent.n_updates, "seed": c.seed,
                       "source": "reward-eval policy (IQL)", "eval_return": last["return_mean"],
                       "eval_success": last["success_rate"]})
        from prefdata.format.read import file_hash

        meta = {"env": self.env_name, "reward": c.reward, "run": c.run, "dataset": c.dataset,
                "dataset_sha256": file_hash(c.dataset), "seed": c.seed,
                "eval_episodes": c.eval_episodes, "reward_scale": c.reward_scale, "final_return": last["return_mean"],
                "final_success": last["success_rate"], "final_score": last["score"],
                "critics_trained": not self.agent.cloning}
        save_state(self.folder / AGENT, offline_agent_state(self.agent, self.obs_stats, meta))
        reference = {"best": self.best, "best_source": self.best_source, "random": self.random_stats[self.value_key],
                     "random_source": f"uniform-random policy on the same {c.eval_episodes} episodes",
                     "value": self.value_key}
        return {"done": True, "env": self.env_name, "reward": c.reward, "run": c.run, "dataset": c.dataset,
                "steps": self.agent.n_updates, "transitions": self.buffer.size, "final_score": last["score"],
                "last_score": float(np.mean([r["score"] for r in self.rows[-LAST:]])),
                "best_score": max(r["score"] for r in self.rows), "final_return": last["return_mean"],
                "final_success": last["success_rate"], **self.final_many(), **self.kept(), "reference": reference,
                "wall_s": last["wall_s"], "outputs": [CURVE, CURVE_PNG, POLICY, AGENT, CHECKPOINT]}

    def evaluate_policy(self, episodes: int) -> dict:
        """The deterministic policy of now on the run's first ``episodes`` evaluation episodes."""
        from prefdata.policy import NumpyPolicy
        from prefdata.rl.evaluation import deterministic, evaluate

        p = NumpyPolicy.from_arrays(f"iql-step{self.agent.n_updates}", self.actor_arrays(), self.env.obs_dim,
                                    self.env.act_dim)
        stats, _ = evaluate(self.env, deterministic(p.name, p.act), episodes, self.config.seed)
        return stats

    def kept(self) -> dict:
        """With ``keep_top``: how many of the pool's episodes the run trained on (a kept episode's
        transitions have consecutive steps; between two episodes the steps jump)."""
        if self.config.keep_top == 1:
            return {}
        steps = np.asarray(self.buffer.source_index)
        return {"keep_top": self.config.keep_top, "episodes_kept": int(1 + np.count_nonzero(np.diff(steps) != 1))}

    def final_many(self) -> dict:
        """With ``final_episodes``: the final policy on that many evaluation episodes."""
        n = self.config.final_episodes
        if not n:
            return {}
        stats = self.evaluate_policy(n)
        return {"final_episodes": n, "final_score_many": score(stats[self.value_key], self.random_stats[self.value_key],
                                                               self.best),
                "final_return_many": stats["return_mean"], "final_success_many": stats["success_rate"]}


def run_policy_check(config: PolicyCheckConfig, resume: bool = False, force: bool = False,
                     progress: bool = False) -> dict:
    """Run (or resume) the check in ``config.out``; returns the summary (``{"done": False}`` if paused)."""
    env = _check_inputs(config)["env"]
    checkpoint = PolicyCheck.open(config.out, config.identity(), resume, force)
    with torch_threads(1):
        return PolicyCheck(config, env, progress).execute(checkpoint)


POLICY_KEYS = ("steps", "eval_every", "eval_episodes", "expectile", "temperature", "hidden", "batch_size")
"""What a grid's [policy] table may set (``reward-eval policy`` options; the rest is the cell's)."""
OPTIONAL_POLICY_KEYS = ("compile", "normalize_obs", "final_episodes", "reward_scale", "keep_top", "train_critics")
"""[policy] settings a cell's config holds only when set to something other than the default, so
that the cells of grids written before them keep their keys."""


def policy_settings(table: dict) -> dict:
    """A grid's [policy] table checked and resolved (defaults filled in) for a cell's config."""
    known = (*POLICY_KEYS, *OPTIONAL_POLICY_KEYS)
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise PrefDataError(f"grid: [policy] does not know {', '.join(unknown)}; known: {', '.join(known)}")
    for option in ("compile", "normalize_obs", "train_critics"):
        if not isinstance(table.get(option, False), bool):
            raise PrefDataError(f"grid: [policy] {option} must be true or false, got {table[option]!r}")
    episodes = table.get("final_episodes", 0)
    if isinstance(episodes, bool) or not isinstance(episodes, int):
        raise PrefDataError(f"grid: [policy] final_episodes must be a whole number, got {episodes!r}")
    kw: dict[str, Any] = {k: (tuple(v) if k == "hidden" else v) for k, v in table.items()}
    probe = PolicyCheckConfig(**{"dataset": "-", "run": "-", **kw})
    settings = {k: (list(getattr(probe, k)) if k == "hidden" else getattr(probe, k)) for k in POLICY_KEYS}
    settings.update({k: getattr(probe, k) for k in OPTIONAL_POLICY_KEYS
                     if getattr(probe, k) != PolicyCheckConfig.__dataclass_fields__[k].default})
    return settings


def policy_metrics(dataset: str | os.PathLike, run_dir: str | os.PathLike | None, out: str | os.PathLike, settings: dict,
                   seed: int, reward: str = "learned") -> dict[str, float]:
    """A sweep cell's downstream metric: the IQL score of its learned reward (``policy_score``, the
    final normalised score; ``policy_best_score``; ``policy_score_last3``, the mean of the last
    ``LAST`` evaluations; ``policy_return``; with ``final_episodes``, ``policy_score_final_many``), resumed where a killed cell
    left it; with ``reward`` true or zero (and no run), the reference lines on the cell's own data."""
    kw: dict[str, Any] = {k: (tuple(v) if k == "hidden" else v) for k, v in settings.items()}
    config = PolicyCheckConfig(**{"dataset": str(dataset), "run": None if run_dir is None else str(run_dir),
                                  "reward": reward, "out": str(out), "seed": seed, **kw})
    summary = run_policy_check(config, resume=Path(out).exists())
    many = {} if "final_score_many" not in summary else {"policy_score_final_many": float(summary["final_score_many"])}
    return {"policy_score": float(summary["final_score"]), "policy_best_score": float(summary["best_score"]),
            "policy_score_last3": float(summary["last_score"]), "policy_return": float(summary["final_return"]), **many}


def build_parser() -> argparse.ArgumentParser:
    from prefdata.common.cli import example, positive_int
    from prefdata.common.options import add_config_options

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
    p.set_defaults(config_fields=add_config_options(p, PolicyCheckConfig, skip=("command", "run", "dataset", "out",
                                                                          "pause_after"),
                                                    choices={"reward": REWARDS, "reward_scale": REWARD_SCALES}))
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
    from prefdata.common.options import config_values

    config = PolicyCheckConfig(**config_values(args, args.config_fields), dataset=args.dataset, run=args.run,
                               out=args.out, pause_after=args.pause_after,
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
