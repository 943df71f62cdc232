"""The learned reward of an online run: a ``reward_learning`` ensemble retrained in process at every
feedback session, on every label gathered so far, with or without MCP mixup.

Each session is ``reward_learning.trainer.Trainer.fit`` (the same gradient step, loss, mixup and
epoch loop with early stop as ``reward-train``) and keeps one Adam optimiser across sessions, as PEBBLE keeps its reward
optimiser for the whole run. The schedule is the trainer's: 'pebble' trains up to ``epochs``
epochs and stops once training accuracy passes 0.97; 'mcp' runs ceil(epochs * n / batch) steps.
The reward-learning method (``config.method``) is the trainer's too; its per-epoch state (RIME's
running bounds, co-teaching's kept share) carries over sessions, as the online RIME keeps its
statistics. SURF draws its unlabelled segments from the whole step store (replay buffer, then any
offline steps) as from one episode, so a segment may straddle an episode end there.
"""

from __future__ import annotations

import os
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch

from prefdata.common.errors import PrefDataError
from prefdata.format import file_hash
from reward_learning import run as runs
from reward_learning.batches import LabelledPairs, SegmentGather
from reward_learning.config import State, TrainConfig, make_plan
from reward_learning.mixup import MixupSpec
from reward_learning.model import RewardEnsemble, RewardModel
from reward_learning.trainer import Trainer


def _empty_pairs() -> LabelledPairs:
    return LabelledPairs(np.zeros((0, 2), np.int64), np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32),
                         np.zeros(0, np.int64))


def check_dims(loaded: RewardModel, obs_dim: int, act_dim: int, env_name: str) -> None:
    """A reward run must take the env's observations and actions."""
    if (loaded.obs_dim, loaded.act_dim) != (obs_dim, act_dim):
        raise PrefDataError(
            f"{loaded.run_dir}: the reward model takes obs_dim={loaded.obs_dim}, act_dim={loaded.act_dim} "
            f"(trained on {loaded.dataset.get('env_id') or loaded.dataset.get('path')}), but env "
            f"{env_name!r} has obs_dim={obs_dim}, act_dim={act_dim}; train a reward on a dataset of this env")


class LearnedReward:
    """The ensemble the agent is trained on, with its optimiser state and random streams.

    ``model`` is a ``reward_learning.RewardModel`` around the live ensemble, so ``predict``,
    ``predict_members`` and ``preference_prob_members`` are the ones every other tool uses.
    """

    def __init__(self, ensemble: RewardEnsemble, config: TrainConfig, mixup: MixupSpec, obs_dim: int,
                 act_dim: int, seed_sequence: np.random.SeedSequence, base: dict | None = None):
        self.config, self.mixup, self.base = config, mixup, base
        self.obs_dim, self.act_dim = obs_dim, act_dim
        # SURF's stream is spawned third, so the order and mixup streams are those of runs before it
        order, mix, surf = seed_sequence.spawn(3)
        self.rngs = {"order": np.random.default_rng(order), "mixup": np.random.default_rng(mix),
                     "surf": np.random.default_rng(surf)}
        info = {"config": asdict(config), "dataset": {"obs_dim": obs_dim, "act_dim": act_dim}}
        self.model = RewardModel(ensemble, obs_dim, act_dim, info=info)
        self.optimizer_state: dict | None = None
        self.method_state: dict = {}
        self.updates: list[dict] = []
        self.min_steps = 0
        """Gradient steps each update takes at least before the 'pebble' schedule may stop early."""

    @property
    def ensemble(self) -> RewardEnsemble:
        return self.model.model

    @classmethod
    def fresh(cls, obs_dim: int, act_dim: int, config: TrainConfig, mixup: MixupSpec,
              seed_sequence: np.random.SeedSequence) -> LearnedReward:
        """A new ensemble with ``reward_learning``'s initialisation (PEBBLE from scratch)."""
        init, rest = seed_sequence.spawn(2)
        ensemble = RewardEnsemble(obs_dim + act_dim, config.hidden, config.layers, config.members)
        ensemble.reset_parameters(torch.Generator().manual_seed(int(init.generate_state(1, np.uint64)[0] >> 1)))
        return cls(ensemble, config, mixup, obs_dim, act_dim, rest)

    @classmethod
    def from_run(cls, run_dir: str | os.PathLike, obs_dim: int, act_dim: int, env_name: str, config: TrainConfig,
                 mixup: MixupSpec, seed_sequence: np.random.SeedSequence) -> LearnedReward:
        """The ensemble of a finished ``reward-train`` run. Its architecture (hidden, layers, members,
        lr, batch) replaces those of ``config``; its dims must be the env's."""
        loaded = runs.load(run_dir)
        check_dims(loaded, obs_dim, act_dim, env_name)
        trained = loaded.config
        config = replace(config, **{k: trained[k] for k in ("hidden", "layers", "members", "lr", "batch")})
        base = {"run": str(Path(run_dir).resolve()), "dataset": loaded.dataset, "mixup": loaded.info["mixup"]["spec"]}
        return cls(loaded.model, config, mixup, obs_dim, act_dim, seed_sequence, base=base)

    @torch.no_grad()
    def predict(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """Ensemble-mean per-step reward. obs: (n, obs_dim), act: (n, act_dim) -> (n,) float32."""
        return self.model.predict(obs, act)

    def step_reward(self, obs: np.ndarray, act: np.ndarray) -> float:
        """The reward of one transition, obs (obs_dim,), act (act_dim,), without predict's checks
        and chunking: this runs once per environment step."""
        with torch.no_grad():
            x = torch.from_numpy(np.concatenate([obs, act]).astype(np.float32)[None])
            return float(self.ensemble.all_members(x).mean())

    def preference_prob_members(self, obs0: np.ndarray, act0: np.ndarray, obs1: np.ndarray,
                                act1: np.ndarray) -> np.ndarray:
        """Per member P(second preferred). Each input (N, H, dim) -> (M, N)."""
        return self.model.preference_prob_members(obs0, act0, obs1, act1)

    def update(self, obs: np.ndarray, act: np.ndarray, start: np.ndarray, label: np.ndarray,
               H: int) -> dict:
        """Train on the labelled pairs. obs: (S, obs_dim), act: (S, act_dim) the flat step store;
        start: (N, 2) int64 first step of both segments in it; label: (N, 2) float32. Returns the
        last epoch's metrics with the epochs taken and why training stopped."""
        cfg = self.config
        pairs = LabelledPairs(np.asarray(start, np.int64), np.asarray(label, np.float32),
                              np.asarray(label, np.float32), np.arange(len(start), dtype=np.int64))
        device = torch.device("cpu")
        gather = SegmentGather(np.concatenate([obs, act], axis=1), H, device)
        method = cfg.new_method()
        # a fresh ensemble knows no env: SURF's tau=auto is then the default 0.99 (give tau= for cheetah)
        env = ((self.base or {}).get("dataset") or {}).get("env") or ""
        method.prepare({"env": env, "segment_length": H}, np.array([0, len(obs)], np.int64))
        trainer = Trainer(cfg, self.mixup, gather, pairs, _empty_pairs(), self.ensemble, device, method, self.rngs)
        if self.optimizer_state is not None:
            trainer.optimizer.load_state_dict(self.optimizer_state)
        state = State(method_state=self.method_state)
        self.ensemble.train()
        seconds = trainer.fit(state, min_steps=self.min_steps)
        self.ensemble.eval()
        self.optimizer_state = trainer.optimizer.state_dict()
        metrics = state.last_metrics
        result = {"n_pairs": len(pairs), "epochs": metrics.get("epoch", 0), "steps": state.step,
                  "train_loss": metrics.get("train_loss"), "train_acc": metrics.get("train_acc"),
                  "stopped": state.stopped, "seconds": round(seconds, 3)}
        self.updates.append(result)
        return result

    def state_dict(self) -> dict:
        return {"ensemble": {k: v.clone() for k, v in self.ensemble.state_dict().items()},
                "optimizer": self.optimizer_state, "rngs": {k: g.bit_generator.state for k, g in self.rngs.items()},
                "updates": list(self.updates), "method_state": dict(self.method_state)}

    def load_state_dict(self, state: dict) -> None:
        self.ensemble.load_state_dict(state["ensemble"])
        self.optimizer_state = state["optimizer"]
        for k, s in state["rngs"].items():
            self.rngs[k].bit_generator.state = s
        self.updates = list(state["updates"])
        self.method_state = dict(state.get("method_state", {}))

    def save_run(self, out: str | os.PathLike, dataset_path: str | os.PathLike, dataset_attrs: dict,
                 command: str) -> Path:
        """Write the ensemble as a finished ``reward_learning`` run folder (``reward_learning.load``
        opens it), its dataset being the online labels file."""
        out = Path(out)
        n_pairs = int(dataset_attrs["n_pairs"])
        dataset = {"path": str(Path(dataset_path).resolve()), "sha256": file_hash(dataset_path), "n_pairs": n_pairs,
                   "obs_dim": self.obs_dim, "act_dim": self.act_dim,
                   "segment_length": int(dataset_attrs["segment_length"]), "domain": dataset_attrs.get("domain"),
                   "env_id": dataset_attrs.get("env_id"), "teacher": dataset_attrs.get("teacher")}
        config = replace(self.config, command=command)
        info = runs.run_info(config, self.mixup, dataset, make_plan(config, max(n_pairs, 1)), n_pairs, 0)
        info["online"] = {"trained_by": "pebble-finetune", "sessions": self.updates, "base": self.base}
        runs.prepare_folder(out, info, resume=False, force=True)
        last = self.updates[-1] if self.updates else {}
        state = State(epoch=sum(u["epochs"] for u in self.updates), step=sum(u["steps"] for u in self.updates),
                      stopped=last.get("stopped", "no feedback session"), last_metrics=last)
        runs.finish(out, self.ensemble, state, sum(u["seconds"] for u in self.updates))
        return out
