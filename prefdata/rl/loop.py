"""The environment loop of off-policy training, shared by ``prefdata train-policy`` and
``pebble-finetune``.

One episode at a time: the simulator is reset with the episode's seed (``episode_seed(seed, TRAIN,
episode)``), uniform-random actions are taken for the first ``random_steps`` steps of the run and
the agent's sampled actions after them, every transition is handed to ``record`` and, once past
``random_steps``, ``update`` runs after each step (one gradient update per environment step).
Episodes end only by the time limit on the nine tasks, so transitions always bootstrap.

Subclasses say what a step stores and what an update is; the loop owns the counters. Checkpoints
belong at episode ends (after ``run_episode``; the run pattern of ``prefdata.rl.run`` takes them
there): every episode's seed is a function of (seed, index), so a run restored there continues
exactly as the uninterrupted one.
"""

from __future__ import annotations

import numpy as np

from prefdata.rl.evaluation import TRAIN, episode_seed


class OffPolicyLoop:
    """``env``: a prefdata env (reset(seed), step(action) -> (obs, reward, success), spec, act_dim).
    ``act(obs)``: the agent's exploring action. ``act_rng``: the generator of the random actions."""

    def __init__(self, env, seed: int, random_steps: int, act_rng: np.random.Generator):
        self.env, self.seed, self.random_steps, self.act_rng = env, seed, random_steps, act_rng
        self.T = env.spec.episode_length
        self.step = 0
        self.episode = 0
        self.updates_from = 0
        """No update before this run step either (a warm start refills an empty buffer first)."""

    # -- what subclasses fill in
    def act(self, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def record(self, obs: np.ndarray, act: np.ndarray, reward: float, success: bool, next_obs: np.ndarray) -> None:
        raise NotImplementedError

    def update(self) -> None:
        raise NotImplementedError

    def begin_episode(self, seed: int) -> None:
        """Called after the reset, before the first step."""

    def before_step(self, episode_return: float, episode_steps: int) -> None:
        """Called before each step (evaluations and feedback sessions go here)."""

    # -- the loop
    def exploring_action(self, obs: np.ndarray) -> np.ndarray:
        if self.step < self.random_steps:
            return self.act_rng.uniform(-1, 1, self.env.act_dim).astype(np.float32)
        return self.act(obs)

    def run_episode(self, max_step: int) -> tuple[float, int]:
        """One episode, cut short at run step ``max_step``. Returns its true return and length."""
        s = episode_seed(self.seed, TRAIN, self.episode)
        obs = self.env.reset(s)
        self.begin_episode(s)
        self.episode += 1
        total, steps = 0.0, 0
        for _ in range(self.T):
            if self.step >= max_step:
                break
            self.before_step(total, steps)
            act = self.exploring_action(obs)
            next_obs, reward, success = self.env.step(act)
            self.record(obs, act, reward, success, next_obs)
            obs = next_obs
            total += reward
            steps += 1
            self.step += 1
            if self.step > self.random_steps and self.step > self.updates_from:
                self.update()
        return total, steps
