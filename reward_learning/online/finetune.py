"""``pebble-finetune``: online preference-based RL (PEBBLE, optionally with MCP), from an offline
reward run or from scratch.

The agent (``prefdata.rl.agent``) learns ONLY from the learned reward, the ensemble mean of
``reward_learning.online.reward_update.LearnedReward``; the simulator's true reward and Meta-world's success
are stored beside each transition, shown to the simulated teacher and measured at evaluations.

Schedule (B-Pref's ``train_PEBBLE.py``), steps counted from 0:
1. ``seed_steps`` uniform-random actions, no updates;
2. from scratch only: unsupervised pre-training until ``seed_steps + unsup_steps``, SAC on the k-NN
   state-entropy reward (``reward_learning.online.entropy``);
3. feedback sessions, the first at ``seed_steps + unsup_steps`` from scratch or at ``seed_steps +
   interval`` from a reward run, then every ``interval`` steps while the ``feedback`` budget of
   queries lasts: ``queries`` pairs from the recent episodes (``reward_learning.online.feedback``), a reward
   update on all labels so far, a relabelling of the whole replay buffer; after the first session
   the critics are reset and ``reset_updates`` extra SAC updates follow, as PEBBLE does;
4. one SAC update per step on the learned reward. ``baseline='sac'`` instead trains on the true
   reward with the same settings, without sessions.

Every ``eval_every`` steps (and at the end) the deterministic policy is evaluated on
``eval_episodes`` episodes (the same simulator seeds every time). Random streams are spawned from
the seed: actions, replay sampling, queries, teacher, reward training, reward init, random-policy
evaluation. Checkpoints are written at episode boundaries only and every episode's simulator seed
is a function of (seed, episode), so a killed and resumed run continues as the uninterrupted one.
The folder, the resume, the step loop, the pause and the summary are the run pattern every training
command shares (``prefdata.rl.run``); ``Finetune`` fills in its steps.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import torch

from prefdata.common.errors import PrefDataError
from prefdata.episodes import Episode, EpisodeSet
from prefdata.rl.buffer import ReplayBuffer
from prefdata.rl.evaluation import deterministic, evaluate
from prefdata.rl.loop import OffPolicyLoop
from prefdata.rl.run import TrainingRun, torch_threads
from prefdata.rollouts import random_behaviour
from prefdata.teachers import Annotator, parse_teacher
from reward_learning.mixup import parse_mixup
from reward_learning.online.config import FinetuneConfig, current_names
from reward_learning.online.curve import CurvePoint, plot_curves, write_curve
from reward_learning.online.entropy import StateEntropyReward
from reward_learning.online.feedback import run_pool_session, run_session
from reward_learning.online.labels import LabelStore, PoolPairStore
from reward_learning.online.methods import AGENT_METHODS
from reward_learning.online.replay import OnlineBuffer
from reward_learning.online.reward_update import LearnedReward, check_dims
from reward_learning.trainer import TrainConfig

_T = TypeVar("_T")

CHECKPOINT_VERSION = 2
"""2: the fast agent of prefdata.rl.agent (other state layout) and evaluation keys return_mean / success_rate."""
CONFIG, CURVE, CURVE_PNG, LABELS, REWARD, CHECKPOINT, LOG = (
    "config.json", "curve.csv", "curve.png", "labels.h5", "reward", "checkpoint.safetensors", "log.txt")
INIT_AGENT = "agent.safetensors"
"""What a ``reward-eval policy`` run leaves for --init-policy (``eval.policy.AGENT``)."""
PICKLE_CHECKPOINT = "checkpoint.pt"
"""Where versions before the pickle-free checkpoint kept theirs: never loaded, removed by --force."""
FILES = (CONFIG, CURVE, CURVE_PNG, LABELS, REWARD, CHECKPOINT, PICKLE_CHECKPOINT, LOG)
KIND = "pebble-finetune"
NOTE = "the run has not finished; `pebble-finetune ... --resume` continues it"
MEAN_RETURN_SOURCE = "mean true return of the agent's last 10 finished training episodes"


# ------------------------------------------------------------------------------------------ pieces

def _seed_of(ss: np.random.SeedSequence) -> int:
    return int(ss.generate_state(1)[0])


class OfflineLabels:
    """A reward run's own dataset, to retrain on beside the online labels ('keep').
    obs: (S, obs_dim), act: (S, act_dim) its pool; start: (N, 2) flat pool steps; label: (N, 2)."""

    def __init__(self, path: str, H: int):
        from prefdata.format import load as load_dataset
        from reward_learning.batches import read_pairs

        if not Path(path).is_file():
            raise PrefDataError(f"offline_labels=keep needs the reward run's dataset, but {path} is not there")
        with load_dataset(path) as ds:
            if ds.segment_length != H:
                raise PrefDataError(f"{path}: segments of {ds.segment_length} steps, the online run uses {H}; "
                                    "give --segment-length to match")
            pairs = read_pairs(ds)
            self.obs, self.act = ds.pool.obs, ds.pool.act
        self.start, self.label = pairs.start, pairs.label


# ---------------------------------------------------------------------------------------- the run

class Finetune(TrainingRun, OffPolicyLoop):
    """One run's live state, on the run pattern every training command shares (``prefdata.rl.run``:
    ``execute`` steps it to ``config.steps``) and the shared environment loop (``prefdata.rl.loop``):
    a unit of work is an episode; evaluations and feedback sessions come before the step they fall
    on. Building one touches no file."""

    kind, files, note, checkpoint_version = KIND, FILES, NOTE, CHECKPOINT_VERSION
    restart = "start the run over with --force"
    pickle_checkpoint, log_file, evaluates_inside_units = PICKLE_CHECKPOINT, LOG, True

    def __init__(self, config: FinetuneConfig, out: Path, progress: bool):
        from prefdata.envs import make_env
        from prefdata.rl.agent import SACAgent

        self.config = c = config
        self.env, self.eval_env = make_env(c.env), make_env(c.env)
        self.spec = self.env.spec
        self.metaworld = self.spec.domain == "metaworld"
        self.H = self._segment_length()
        offline = None
        if c.init_policy:
            from prefdata.rl.iql import load_offline_agent

            offline = load_offline_agent(Path(c.init_policy) / INIT_AGENT)
        self.sac_config = sac_settings(c, offline)
        # New streams go at the end: spawned children keep their index, so older runs keep their draws.
        names = ("act", "sample", "query", "teacher", "reward_train", "reward_init", "critic", "pool")
        streams = dict(zip(names, np.random.SeedSequence(c.seed).spawn(len(names))))
        self.rng = {k: np.random.default_rng(streams[k]) for k in ("act", "sample", "query", "teacher", "pool")}
        self.critic_seed = _seed_of(streams["critic"])
        # From an offline agent the seed steps are its own actions (no update during them), not uniform ones.
        OffPolicyLoop.__init__(self, self.env, c.seed, 0 if c.init_policy else c.seed_steps, self.rng["act"])
        if c.init_policy:
            self.updates_from = c.seed_steps
        TrainingRun.__init__(self, out, total=c.steps, eval_every=c.eval_every, checkpoint_every=c.checkpoint_every,
                             pause_after=c.pause_after, progress=progress, title=f"pebble {self.spec.name}")
        self.agent = SACAgent(self.env.obs_dim, self.env.act_dim, self.sac_config, seed=c.seed, compile=c.compile)
        self.offline_agent: dict | None = None
        """The IQL agent's meta (--init-policy): where the initial policy came from."""
        if offline is not None:
            self.agent.start_from_offline(offline)
            from prefdata.format.read import file_hash

            self.offline_agent = {**offline["meta"], "n_updates": offline["n_updates"],
                                  "sha256": file_hash(Path(str(c.init_policy)) / INIT_AGENT)}
        self.buffer = OnlineBuffer(c.steps + self.T, self.env.obs_dim, self.env.act_dim)
        params = parse_teacher(c.teacher)
        self.annotator = Annotator(name=params.name, params=params)
        self.store = LabelStore(self.H)
        self.entropy = StateEntropyReward(k=c.knn_k)
        self.agent_method = AGENT_METHODS[c.agent_method](c)
        """How the agent uses the learned reward (reward_learning.online.methods)."""
        self._learned_parts(streams)
        self.queries_used = self.n_sessions = 0
        self.next_session = c.first_session()
        self.curve: list[CurvePoint] = []
        self.train_returns: list[float] = []
        self.episode_steps = 0
        """Steps of the episode just run (a full one is a place to checkpoint)."""
        self.heldout: list[Episode] = []
        self.random_policy: dict = {}

    def _segment_length(self) -> int:
        """The queried segments' length, refused where no segment could be cut in time."""
        c, T = self.config, self.spec.episode_length
        H = c.segment_length or self.spec.default_segment_length
        if H > T:
            raise PrefDataError(f"segment length {H} is longer than {self.spec.name}'s episodes ({T} steps)")
        if c.baseline != "sac" and c.first_session() < H:
            raise PrefDataError(f"the first feedback session (step {c.first_session()}) comes before one segment "
                                f"({H} steps) has been collected")
        return H

    def _learned_parts(self, streams: dict) -> None:
        """The learned reward and what it brings (none for the 'sac' baseline): the reward run's
        pool for pool queries and pool replay, relabelled by it."""
        c = self.config
        self.reward: LearnedReward | None = None
        self.offline: OfflineLabels | None = None
        self.reward_stats = (0.0, 1.0)
        """(mean, std) the agent's reward is standardised with (set at every relabelling)."""
        self.pool: ReplayBuffer | None = None
        self.pool_pairs = PoolPairStore()
        """Answered agent-against-pool queries (pool_queries)."""
        self.query_pool: EpisodeSet | None = None
        if c.baseline != "none":
            return
        self.reward = self._make_reward(self.env.obs_dim, self.env.act_dim, streams)
        self.reward.min_steps = c.reward_min_steps
        if c.pool_queries > 0:
            self.query_pool = self._dataset_pool()
        if c.pool_ratio > 0:
            self.pool = self._pool_buffer()
        self.stats_pool: ReplayBuffer | None = None
        """With --init-policy, the transitions the offline agent learned on where the replayed pool is
        not them (no pool replay, or an IQL / %BC run on its top episodes, ``--keep-top``): their
        rewards, not the replayed pool's, join every standardisation, so the reward stays on the scale
        IQL's critics learned."""
        if c.init_policy and c.standardize:
            # IQL learned on its transitions' rewards standardised over them: the agent's start on that scale.
            keep_top = self._offline_keep_top()
            if keep_top < 1:
                self.stats_pool = self._offline_transitions(keep_top)
                self._check_kept(self.stats_pool.size)
            elif self.pool is None:
                self.stats_pool = self._pool_buffer()
            pool = self.stats_pool if self.stats_pool is not None else self.pool
            assert pool is not None
            values = self.agent_reward(pool.obs, pool.act).astype(np.float64)
            std = float(values.std())
            self.reward_stats = (float(values.mean()), std if std > 1e-8 else 1.0)
        if self.pool is not None:
            self.relabel_pool()

    def _make_reward(self, obs_dim: int, act_dim: int, streams: dict) -> LearnedReward:
        c = self.config
        mixup = parse_mixup(c.mixup).resolve(self.spec.domain)
        schedule = c.reward_schedule or ("mcp" if mixup.enabled else "pebble")
        tc = TrainConfig(hidden=c.reward_hidden, layers=c.reward_layers, members=c.reward_members,
                         epochs=c.reward_epochs, schedule=schedule, mixup=c.mixup, method=c.reward_method,
                         seed=c.seed, threads=c.threads, val_fraction=0.0)
        if c.reward is None:
            return LearnedReward.fresh(obs_dim, act_dim, tc, mixup, streams["reward_init"])
        reward = LearnedReward.from_run(c.reward, obs_dim, act_dim, c.env, tc, mixup, streams["reward_train"])
        if c.offline_labels == "keep" and reward.base is not None:  # from_run always sets base
            self.offline = OfflineLabels(reward.base["dataset"]["path"], self.H)
        return reward

    @property
    def learned(self) -> LearnedReward:
        """The learned reward, where the schedule guarantees one (every baseline but 'sac')."""
        if self.reward is None:
            raise AssertionError("the 'sac' baseline has no learned reward")
        return self.reward

    # -- logging and files
    def log(self, message: str) -> None:
        super().log(f"step {self.step}: {message}")

    def write_curve(self) -> None:
        write_curve(self.folder / CURVE, self.curve)
        name = "SAC (true reward)" if self.config.baseline == "sac" else (
            "PEBBLE" + (f" + MCP ({self.config.mixup})" if parse_mixup(self.config.mixup).enabled else ""))
        if self.agent_method.title:
            name += f" + {self.agent_method.title}"
        plot_curves([(name, self.curve)], self.folder / CURVE_PNG,
                    title=f"{self.spec.env_id}, teacher {self.config.teacher}",
                    references=[("random policy", self.random_policy)] if self.random_policy else [],
                    learned_axis=self.reward is not None)

    def config_json(self) -> dict:
        c = self.config
        return {"identity": c.identity(), "config": {**asdict(c), "sac_hidden": c.sac_hidden},
                "sac": self.sac_config.to_dict(), "env_id": self.spec.env_id, "segment_length": self.H,
                "first_session": c.first_session(), "command": c.command}

    @classmethod
    def stored_identity(cls, stored: dict) -> dict:
        return current_names(super().stored_identity(stored))

    # -- checkpoints
    def state(self) -> dict:
        return {
            "identity": self.config.identity(),
            "step": self.step, "episode": self.episode, "queries_used": self.queries_used,
            "n_sessions": self.n_sessions, "next_session": self.next_session,
            "curve": [asdict(p) for p in self.curve], "train_returns": self.train_returns,
            "heldout": [e._asdict() for e in self.heldout], "random_policy": self.random_policy,
            "agent": self.agent.state_dict(), "buffer": self.buffer.arrays(),
            "labels": self.store.state(), "pool_labels": self.pool_pairs.state(),
            "sessions": self.store.sessions, "entropy": self.entropy.stats.state_dict(),
            "rng": {k: g.bit_generator.state for k, g in self.rng.items()},
            "reward": None if self.reward is None else self.reward.state_dict(),
            "reward_stats": list(self.reward_stats),
            "init_policy_sha256": None if self.offline_agent is None else self.offline_agent["sha256"],
        }

    def checkpointed(self, state: dict) -> None:
        self.log("checkpoint")

    def restore(self, state: dict, source: Path) -> None:
        if not isinstance(state.get("identity"), dict) or current_names(state["identity"]) != self.config.identity():
            raise PrefDataError(f"{source} belongs to a run with other settings")
        started = state.get("init_policy_sha256")
        now = None if self.offline_agent is None else self.offline_agent["sha256"]
        if started != now:
            raise PrefDataError(f"{source}: the run started from another initial policy than {self.config.init_policy} "
                                "holds now (its agent.safetensors changed); start the run over with --force")
        for k in ("step", "episode", "queries_used", "n_sessions", "next_session", "train_returns", "random_policy"):
            setattr(self, k, state[k])
        self.curve = [CurvePoint(**p) for p in state["curve"]]
        self.heldout = [Episode(**e) for e in state["heldout"]]
        self.agent.load_state_dict(state["agent"])
        self.buffer.load_arrays(state["buffer"])
        self.store.load_state(state["labels"], state["sessions"])
        if "pool_labels" in state:
            self.pool_pairs.load_state(state["pool_labels"])
        self.entropy.stats.load_state_dict(state["entropy"])
        for k, s in state["rng"].items():
            self.rng[k].bit_generator.state = s
        if self.reward is not None:
            self.reward.load_state_dict(state["reward"])
        self.reward_stats = (float(state["reward_stats"][0]), float(state["reward_stats"][1]))
        if self.pool is not None:  # a function of the restored ensemble and stats
            self.relabel_pool()
        if self.curve:
            self.write_curve()
        self.log(f"resumed (episode {self.episode})")

    # -- the three things that happen between steps
    def evaluate(self) -> None:
        c = self.config
        agent = deterministic(f"pebble-agent-step{self.step}", lambda o: self.agent.act(o, deterministic=True))
        if c.init_policy:  # the policy check's evaluator (a numpy snapshot), so step 0 is IQL's final evaluation
            from prefdata.policy import NumpyPolicy

            p = NumpyPolicy.from_arrays(agent.name, self.agent.actor_arrays(), self.env.obs_dim, self.env.act_dim,
                                        self.sac_config.log_std_min, self.sac_config.log_std_max)
            agent = deterministic(p.name, p.act)
        stats, episodes = evaluate(self.eval_env, agent, c.eval_episodes, c.seed,
                                   None if self.reward is None else self.reward.predict, record_physics=True)
        self.heldout.append(episodes[0])
        recent = self.train_returns[-10:]
        self.curve.append(CurvePoint(
            step=self.step, episodes=self.episode, queries=self.queries_used, labels=len(self.store),
            eval_return=stats["return_mean"], eval_return_std=stats["return_std"],
            eval_success=stats["success_rate"] if self.metaworld else math.nan,
            eval_learned_return=stats["learned_return"], train_return=float(np.mean(recent)) if recent else math.nan,
            wall_s=round(self.wall_s(), 1), reward_spearman=self.reward_spearman(),
            ensemble_std=self.ensemble_std(episodes)))
        self.write_curve()
        self.log(f"eval return {stats['return_mean']:.1f} +- {stats['return_std']:.1f}, success {stats['success_rate']:.2f}, "
                 f"learned return {stats['learned_return']:.1f}")

    def reward_spearman(self) -> float:
        """Spearman of learned against true return over the last 10 finished training episodes."""
        if self.reward is None:
            return math.nan
        starts, lengths = self.buffer.episode_bounds()
        done = np.flatnonzero(lengths == self.T)[-10:]
        if len(done) < 3:
            return math.nan
        from scipy.stats import spearmanr

        episodes = self.buffer.episodes(done, "pebble-agent")
        learned = self.learned.predict(episodes.obs, episodes.act)
        bounds = episodes.offsets
        true = [float(episodes.reward[a:b].sum()) for a, b in zip(bounds[:-1], bounds[1:])]
        pred = [float(learned[a:b].sum()) for a, b in zip(bounds[:-1], bounds[1:])]
        rho = spearmanr(pred, true).statistic
        return float(rho) if np.isfinite(rho) else math.nan

    def ensemble_std(self, episodes: list[Episode]) -> float:
        """Mean over the evaluation episodes' steps of the members' std of the per-step reward."""
        if self.reward is None:
            return math.nan
        obs = np.concatenate([e.obs for e in episodes])
        act = np.concatenate([e.act for e in episodes])
        return float(self.learned.model.predict_members(obs, act).std(axis=0).mean())

    def session(self, running_return: float, running_steps: int) -> None:
        c = self.config
        n = min(c.queries, c.feedback - self.queries_used)
        _, lengths = self.buffer.episode_bounds()
        usable = np.flatnonzero(lengths >= self.H)[-c.query_window:]
        window = self.buffer.episodes(usable, "pebble-agent", self.metaworld)
        recent = self.train_returns[-10:]
        # Before the first episode ends, the running one's return scaled to a full episode stands in.
        mean_return = float(np.mean(recent)) if recent else running_return * self.T / max(running_steps, 1)
        uniform = c.from_scratch and self.n_sessions == 0
        n_pool = int(round(c.pool_queries * n)) if self.query_pool is not None else 0
        model = None if uniform else self.learned.model
        labels = run_session(window, usable, n - n_pool, self.H, self.T, self.annotator, mean_return,
                             self.rng["query"], self.rng["teacher"], model, self.step, c.query,
                             c.init_factor, MEAN_RETURN_SOURCE, obs_keys=self.env.obs_keys)
        self.store.add(labels)
        answered = len(labels.pairs)
        if n_pool:
            assert self.query_pool is not None
            mixed = run_pool_session(window, usable, self.query_pool, n_pool, self.H, self.T, self.annotator,
                                     mean_return, self.rng["query"], self.rng["teacher"], model, c.query,
                                     c.init_factor, obs_keys=self.env.obs_keys)
            self.pool_pairs.add(mixed)
            answered += len(mixed.answered)
            self.store.sessions[-1].update({"n_pool_queries": n_pool, "n_pool_labels": len(mixed.answered)})
        self.queries_used += n
        update = {"n_pairs": 0, "stopped": "no answered query"}
        if len(self.store) + len(self.pool_pairs):
            update = self.learned.update(*self._training_pairs(), self.H)
            self.relabel()
        self.store.sessions[-1]["reward_update"] = update
        self._end_session()
        self.log(f"session {self.n_sessions}: {n} queries ({n_pool} against the pool), {answered} answered "
                 f"(threshold mean return {mean_return:.1f}); reward update {update}")

    def frozen_session(self) -> None:
        """A feedback round of a run with ``feedback`` 0 (a reward run kept as it is): no query and no reward
        update, but at the same steps the relabelling (with ``standardize``, the stats over the
        buffer and the pool) and after the first the critic reset that a run with labels has, so
        that the ablation takes away the reward updates alone. It is not listed among the sessions
        (no label was asked)."""
        self.relabel()
        self._end_session()
        self.log(f"session {self.n_sessions} (feedback 0): no queries, no reward update; relabelled "
                 f"(reward stats {self.reward_stats[0]:.4g}, {self.reward_stats[1]:.4g})")

    def _end_session(self) -> None:
        """After the first session the critics are reset (PEBBLE), unless they came from the offline agent."""
        c = self.config
        if self.n_sessions == 0 and c.reset_critic and not c.init_policy:
            self.agent.reset_critic(seed=self.critic_seed)
            for _ in range(c.reset_updates):
                self.agent.update(self.buffer.sample(self.sac_config.batch_size, self.rng["sample"]))
        self.n_sessions += 1
        self.next_session += c.interval

    def _training_pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(obs (S, obs_dim), act (S, act_dim), start (N, 2), label (N, 2)) over every label: the online
        ones in the buffer, then (offline_labels='keep') the reward run's own after them."""
        start, label = self.store.pair_starts(self.buffer), self.store.pairs.label
        obs, act = self.buffer.obs, self.buffer.transitions.act[:self.buffer.size]
        n_buffer = len(obs)
        if len(self.pool_pairs):  # agent against pool: the pool's steps laid after the buffer's
            start = np.concatenate([start, self.pool_pairs.pair_starts(self.buffer, n_buffer)])
            label = np.concatenate([label, self.pool_pairs.arrays["label"]])
        if self.offline is not None:
            o = self.offline
            start = np.concatenate([start, o.start + n_buffer])
            label = np.concatenate([label, o.label])
            obs, act = np.concatenate([obs, o.obs]), np.concatenate([act, o.act])
        elif len(self.pool_pairs):
            assert self.query_pool is not None
            obs, act = np.concatenate([obs, self.query_pool.obs]), np.concatenate([act, self.query_pool.act])
        return obs, act, start, label

    # -- the agent's reward: mean - k * std over the members, standardised (pessimism, standardize)
    def agent_reward(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """(n,) float32 before standardisation. obs (n, obs_dim), act (n, act_dim). With k = 0 this is
        the ensemble mean exactly as ``LearnedReward.predict`` gives it."""
        if self.config.pessimism == 0:
            return self.learned.predict(obs, act)
        members = self.learned.model.predict_members(obs, act)
        return (members.mean(axis=0) - self.config.pessimism * members.std(axis=0)).astype(np.float32)

    def step_reward(self, obs: np.ndarray, act: np.ndarray) -> float:
        """The reward of the step just taken, standardised with the last relabelling's stats."""
        c = self.config
        if c.pessimism == 0:
            r = self.learned.step_reward(obs, act)
        else:
            with torch.no_grad():
                x = torch.from_numpy(np.concatenate([obs, act]).astype(np.float32)[None])
                m = self.learned.ensemble.all_members(x)
                r = float(m.mean() - c.pessimism * m.std(unbiased=False))
        if not c.standardize:
            return r
        mean, std = self.reward_stats
        return (r - mean) / std

    def relabel(self) -> None:
        """Every stored transition (and the pool's) gets the agent's reward under the current
        ensemble; with ``standardize`` the stats are taken over both and applied to both."""
        c = self.config
        self.buffer.relabel(self.agent_reward)
        if self.pool is not None:
            self.pool.reward[:self.pool.size] = self.agent_reward(self.pool.obs, self.pool.act)
        if c.standardize:
            parts = [self.buffer.transitions.reward[:self.buffer.size]]
            if self.pool is not None:
                parts.append(self.pool.reward[:self.pool.size])
            counted = parts if self.stats_pool is None else [
                parts[0], self.agent_reward(self.stats_pool.obs, self.stats_pool.act)]  # the offline agent's, not the replayed pool's
            values = np.concatenate(counted).astype(np.float64)
            mean, std = float(values.mean()), float(values.std())
            self.reward_stats = (mean, std if std > 1e-8 else 1.0)
            for r in parts:
                r -= np.float32(self.reward_stats[0])
                r /= np.float32(self.reward_stats[1])

    def relabel_pool(self) -> None:
        """The pool's rewards from the current ensemble and stats (at the start and on resume)."""
        assert self.pool is not None
        r = self.agent_reward(self.pool.obs, self.pool.act)
        if self.config.standardize:
            r = (r - np.float32(self.reward_stats[0])) / np.float32(self.reward_stats[1])
        self.pool.reward[:self.pool.size] = r

    def _dataset_pool(self, setting: str = "pool_queries") -> EpisodeSet:
        """The reward run's dataset pool (true rewards), which ``setting`` needs."""
        from prefdata.format import load as load_dataset

        base = self.learned.base or {}
        path = (base.get("dataset") or {}).get("path")
        if not path or not Path(path).is_file():
            raise PrefDataError(f"{setting} needs the reward run's dataset, but {path} is not there")
        with load_dataset(path) as ds:
            if ds.segment_length != self.H and setting == "pool_queries":
                raise PrefDataError(f"{path}: segments of {ds.segment_length} steps, the online run uses {self.H}; "
                                    "give --segment-length to match")
            pool = ds.pool
            return EpisodeSet(obs=pool.obs, act=pool.act, reward=pool.reward, offsets=pool.offsets,
                              source_policy=pool.source_policy, source_seed=pool.source_seed)

    def _init_policy_value(self, name: str, read: Callable[[Any], _T]) -> _T:
        """``read(json of the --init-policy run's file name)``; an unreadable file or field is one line."""
        import json

        path = Path(str(self.config.init_policy)) / name
        try:
            return read(json.loads(path.read_text()))
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise PrefDataError(f"--init-policy: {path} cannot be read ({type(e).__name__}: {e})") from None

    def _offline_keep_top(self) -> float:
        """The fraction of the pool's episodes the --init-policy run trained on (its config.json; 1 for
        a run on the whole pool)."""
        return self._init_policy_value("config.json", lambda d: float(d["config"].get("keep_top", 1.0)))

    def _check_kept(self, size: int) -> None:
        """The kept transitions ranked again here are as many as the --init-policy run trained on (its
        summary's ``transitions``): a tie at the threshold broken otherwise would be refused, not used."""
        trained = self._init_policy_value("summary.json", lambda d: int(d["transitions"]))
        if trained != size:
            raise PrefDataError(f"--init-policy {self.config.init_policy}: its run trained on {trained} transitions of "
                                f"the pool's top episodes, ranking them again here kept {size}")

    def _offline_transitions(self, keep_top: float) -> ReplayBuffer:
        """The transitions an --init-policy run on the pool's top episodes kept: the same ranking
        (``prefdata.rl.buffer.top_episode_mask``), by the same reward (its reward run, checked to be
        this run's, or the true or a zero one), as ``reward-eval policy`` made for it."""
        from prefdata.rl.buffer import top_episode_mask

        pool = self._dataset_pool("pool_ratio")
        buffer = ReplayBuffer.from_episodes(pool.obs, pool.act, pool.offsets)
        reward = str((self.offline_agent or {}).get("reward", "learned"))
        if reward == "zero":  # every episode ties: all kept
            return buffer
        raw = (np.asarray(pool.reward, np.float64)[buffer.source_index] if reward == "true" else
               np.asarray(self.learned.predict(buffer.obs, buffer.act), np.float64))
        return buffer.select(top_episode_mask(buffer, pool.offsets, raw, keep_top,
                                              str(self.config.init_policy)))

    def _pool_buffer(self) -> ReplayBuffer:
        pool = self._dataset_pool("pool_ratio")
        return ReplayBuffer.from_episodes(pool.obs, pool.act, pool.offsets)

    def sample_batch(self):
        """One SAC batch: ``round(pool_ratio * B)`` transitions from the pool, the rest from the
        agent's replay buffer (pool rows last)."""
        B = self.sac_config.batch_size
        n_pool = int(round(self.config.pool_ratio * B)) if self.pool is not None else 0
        online = self.buffer.sample(B - n_pool, self.rng["sample"])
        if n_pool == 0:
            return online
        offline = self.pool.sample(n_pool, self.rng["pool"])
        return type(online)(*(torch.cat([a, b]) for a, b in zip(online, offline)))

    def sac_update(self) -> None:
        c = self.config
        self.agent_method.before_update(self)
        batch = self.sample_batch()
        if c.from_scratch and self.n_sessions == 0:
            intrinsic = self.entropy(batch.obs, torch.from_numpy(self.buffer.obs))
            batch = batch._replace(reward=intrinsic[:, None])
        else:
            batch = self.agent_method.batch(self, batch)
        self.agent.update(batch)

    # -- the run's steps (prefdata.rl.run.TrainingRun)
    @property
    def position(self) -> int:
        return self.step

    def start(self) -> None:
        """The random policy, measured once on the evaluation episodes (the floor to beat)."""
        c = self.config
        self.random_policy, _ = evaluate(self.eval_env, random_behaviour(self.env.act_dim), c.eval_episodes, c.seed,
                                         record_physics=True)
        self.log(f"random policy: return {self.random_policy['return_mean']:.1f}")
        fit = c.labels_that_fit()
        if c.baseline == "none" and fit < c.feedback:
            self.log(f"note: {fit} of the {c.feedback} queries fit in {c.steps} steps (sessions of {c.queries} "
                     f"from step {c.first_session()}, every {c.interval}); the rest are never asked")

    def advance(self) -> None:
        """One episode (cut short at ``steps``)."""
        total, self.episode_steps = self.run_episode(self.config.steps)
        if self.episode_steps == self.T:
            self.train_returns.append(total)
            self.show(ret=f"{total:.0f}", queries=self.queries_used)

    def checkpoint_due(self) -> bool:
        """At full episode ends only, so a resumed run starts a fresh episode as this one would; the
        last full episode before the end always gets one, so a finished run can be extended."""
        due = self.step - self.last_checkpoint >= self.config.checkpoint_every or self.step + self.T > self.config.steps
        return self.episode_steps == self.T and due

    def evaluated(self) -> bool:
        return bool(self.curve) and self.curve[-1].step == self.step

    # -- the environment loop's steps (prefdata.rl.loop.OffPolicyLoop)
    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.agent.act(obs)

    def begin_episode(self, seed: int) -> None:
        self.buffer.start_episode(seed)

    def before_step(self, episode_return: float, episode_steps: int) -> None:
        c = self.config
        if self.evaluation_due():
            self.evaluate()
        if c.baseline == "none" and self.step == self.next_session:
            if self.queries_used < c.feedback:
                self.session(episode_return, episode_steps)
            elif c.feedback == 0:
                self.frozen_session()

    def record(self, obs: np.ndarray, act: np.ndarray, reward: float, success: bool, next_obs: np.ndarray) -> None:
        learned = reward if self.reward is None else self.step_reward(obs, act)
        self.buffer.add(obs, act, learned, reward, success, next_obs)

    def update(self) -> None:
        self.sac_update()

    # -- the results
    def summarize(self) -> dict:
        """The labels as a dataset and the final reward as a reward-train run folder; the summary."""
        outputs = {"curve": CURVE, "curve_png": CURVE_PNG, "checkpoint": CHECKPOINT}
        if self.reward is not None and self.store.n_queries:
            self._write_labels_and_reward()
            outputs.update(labels=LABELS, reward_run=REWARD)
        last = self.curve[-1]
        return {
            "done": True, "env": self.spec.name, "env_id": self.spec.env_id, "steps": self.step,
            "episodes": self.episode, "queries": self.queries_used, "labels": len(self.store),
            "pool_labels": len(self.pool_pairs), "sessions": self.store.sessions, "final_eval_return": last.eval_return,
            "final_eval_success": last.eval_success, "best_eval_return": max(p.eval_return for p in self.curve),
            "random_policy": self.random_policy, "wall_s": round(self.wall_s(), 1),
            "started_from": self.reward.base if self.reward is not None else None,
            "offline_labels": self.offline_label_count(), "online_labels": len(self.store) + len(self.pool_pairs),
            "initial_policy": self.offline_agent, "outputs": outputs,
        }

    def offline_label_count(self) -> int:
        """Labels of the reward run's own dataset: what the reward knew before the first online label
        (they count toward a run's budget as online ones do)."""
        base = (self.reward.base or {}) if self.reward is not None else {}
        path = (base.get("dataset") or {}).get("path")
        if not path or not Path(path).is_file():
            return 0
        from prefdata.format import load as load_dataset

        with load_dataset(path) as ds:
            return len(ds)

    def _write_labels_and_reward(self) -> None:
        from prefdata.format import load as load_dataset

        c = self.config
        heldout = EpisodeSet.from_episodes(self.heldout, self.env.physics_layout) if self.heldout else None
        attrs = {"env": self.spec.name, "env_id": self.spec.env_id, "domain": self.spec.domain,
                 "obs_keys": list(self.env.obs_keys), "episode_length": self.T, "seed": c.seed,
                 "seeds": {"master": c.seed}, "source": {"kind": "pebble-finetune", "config": c.identity()},
                 "query_selection": c.query, "command": c.command or "reward_learning.online.finetune (Python API)"}
        path = self.store.write(self.folder / LABELS, self.buffer, heldout, self.annotator, attrs, self.metaworld,
                                force=True)
        with load_dataset(path) as ds:
            ds_attrs = dict(ds.attrs)
        self.learned.save_run(self.folder / REWARD, path, ds_attrs, c.command)


def sac_settings(config: FinetuneConfig, offline: dict | None = None):
    """The run's ``prefdata.rl.agent.SACConfig``: the preset with the overrides given; with the
    initial policy's agent (``offline``), its widths (its networks are taken as they are)."""
    from prefdata.rl.agent import sac_preset

    sac = sac_preset(config.sac)
    if offline is not None:
        sac = replace(sac, hidden=tuple(offline["hidden"]))
    elif config.sac_hidden:
        sac = replace(sac, hidden=config.sac_hidden)
    if config.sac_batch:
        sac = replace(sac, batch_size=config.sac_batch)
    return sac


def check_init_policy(config: FinetuneConfig, env) -> None:
    """--init-policy: a finished `reward-eval policy` run on this task, whose reward is this run's
    (the same reward run, or a zero or true reward: a behaviour-cloning or an oracle start)."""
    from prefdata.common.runfolder import INCOMPLETE, SUMMARY
    from prefdata.envs import env_spec
    from prefdata.rl.iql import load_offline_agent
    from reward_learning.run import load

    folder = Path(str(config.init_policy))
    if not (folder / INIT_AGENT).is_file():
        raise PrefDataError(f"--init-policy {folder}: no {INIT_AGENT} there (a finished `reward-eval policy` run "
                            "writes it; runs finished before it existed must be run again)")
    if (folder / INCOMPLETE).exists() or not (folder / SUMMARY).is_file():
        raise PrefDataError(f"--init-policy {folder}: the policy check has not finished (its {INIT_AGENT} is an "
                            "earlier run's); finish it with `reward-eval policy ... --resume`")
    offline = load_offline_agent(folder / INIT_AGENT)
    meta = offline["meta"]
    dataset = load(str(config.reward)).dataset
    if meta.get("dataset_sha256") != dataset.get("sha256"):
        raise PrefDataError(f"--init-policy {folder}: IQL learned on {meta.get('dataset')}, the reward run on "
                            f"{dataset.get('path')} (other contents): the agent's pool must be the reward run's")
    if env_spec(str(meta.get("env"))).name != env.spec.name:
        raise PrefDataError(f"--init-policy {folder}: IQL learned {meta.get('env')}, this run is {env.spec.name}")
    if (offline["obs_dim"], offline["act_dim"]) != (env.obs_dim, env.act_dim):
        raise PrefDataError(f"--init-policy {folder}: its networks take obs {offline['obs_dim']} / act "
                            f"{offline['act_dim']}, {env.spec.name} has {env.obs_dim} / {env.act_dim}")
    if meta.get("reward_scale", "standardise") != "standardise":
        raise PrefDataError(f"--init-policy {folder}: IQL scaled its reward by {meta['reward_scale']}, fine-tuning "
                            "standardises it (mean 0, std 1 over the pool), so its critics' values would be in other "
                            "units; train the initial policy with --reward-scale standardise")
    if config.sac_hidden and tuple(config.sac_hidden) != tuple(offline["hidden"]):
        raise PrefDataError(f"--sac-hidden {list(config.sac_hidden)}: the initial policy's networks are "
                            f"{list(offline['hidden'])} wide, and SAC takes them as they are")
    if meta.get("reward") == "learned" and Path(str(meta.get("run"))).resolve() != Path(str(config.reward)).resolve():
        raise PrefDataError(f"--init-policy {folder}: its critics learned the reward of {meta.get('run')}, this run "
                            f"goes on from {config.reward}; give the reward run IQL was trained on")


def finetune(config: FinetuneConfig, out: str | os.PathLike, resume: bool = False, force: bool = False,
             progress: bool = False) -> dict:
    """Run (or resume, or extend to more steps) an online run in folder ``out``; returns the summary
    (``{"done": False, ...}`` when ``pause_after`` stopped it)."""
    if config.reward is not None:
        from prefdata.envs import make_env
        from reward_learning.run import load

        # Fail before any folder is touched: a missing, unfinished or damaged run, or the wrong dims.
        env = make_env(config.env)
        check_dims(load(config.reward), env.obs_dim, env.act_dim, config.env)
        if config.init_policy:
            check_init_policy(config, env)
    checkpoint = Finetune.open(out, config.identity(), resume, force)
    with torch_threads(config.threads):
        return Finetune(config, Path(out), progress).execute(checkpoint)
