"""A learned reward inside any RL library: the paper's nine tasks as gymnasium environments, and
wrappers that replace an environment's reward with a ``reward-train`` run's.

    import reward_learning
    from reward_learning.wrappers import LearnedReward, TaskEnv

    env = LearnedReward(TaskEnv("walker"), reward_learning.load("runs/walker-mcp"))
    # any gymnasium agent; the true reward of each step is in info["true_reward"]

    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv
    from reward_learning.wrappers import VecLearnedReward

    venv = VecLearnedReward(DummyVecEnv([lambda: TaskEnv("walker")]), reward_learning.load("runs/walker-mcp"))
    SAC("MlpPolicy", venv).learn(100_000)

The reward of a step is the run's ensemble-mean prediction for the observation the action was taken
in and the action (``model.predict(obs_t, a_t)``, as the pools and the policy check use it);
nothing is standardised. ``TaskEnv`` gives the observations the datasets store (dm_control's keys
flattened in order, float32), actions in [-1, 1], and ends an episode by its time limit
(``truncated``; never ``terminated``), as the tasks do; ``reset(seed=S)`` is the pools' episode seed S.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.reward_model import RewardModelProtocol


class TaskEnv(gymnasium.Env):
    """One of the nine tasks (``prefdata.envs``) as a gymnasium environment. Without a seed, reset
    draws the next episode seed from a generator seeded by the first ``reset(seed=...)`` (or 0)."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, name: str):
        from prefdata.envs import make_env

        self.task = make_env(name)
        self.spec_name = self.task.spec.name
        self.episode_length = self.task.spec.episode_length
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (self.task.obs_dim,), np.float32)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (self.task.act_dim,), np.float32)
        self._seeds = np.random.default_rng(0)
        self._t = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
            episode_seed = int(seed)
        else:
            episode_seed = int(self._seeds.integers(2**31))
        self._t = 0
        return self.task.reset(episode_seed).astype(np.float32), {"episode_seed": episode_seed}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = np.clip(np.asarray(action, np.float32), -1.0, 1.0)
        obs, reward, success = self.task.step(a)
        self._t += 1
        info = {"success": bool(success)} if self.task.spec.domain == "metaworld" else {}
        return obs.astype(np.float32), float(reward), False, self._t >= self.episode_length, info


def _check_dims(model: RewardModelProtocol, obs_dim: int, act_dim: int) -> None:
    if (model.obs_dim, model.act_dim) != (obs_dim, act_dim):
        raise PrefDataError(f"the reward model takes obs {model.obs_dim} / act {model.act_dim}, the environment has "
                            f"obs {obs_dim} / act {act_dim}")


class LearnedReward(gymnasium.Wrapper):
    """``env`` with each step's reward replaced by ``model``'s for (the observation acted in, the
    action); the environment's own reward is kept in ``info["true_reward"]``."""

    def __init__(self, env: gymnasium.Env, model: RewardModelProtocol):
        super().__init__(env)
        if not isinstance(env.action_space, gymnasium.spaces.Box) or not isinstance(env.observation_space,
                                                                                   gymnasium.spaces.Box):
            raise PrefDataError("LearnedReward needs Box observation and action spaces")
        obs_shape, act_shape = env.observation_space.shape, env.action_space.shape
        if len(obs_shape) != 1 or len(act_shape) != 1:
            raise PrefDataError("LearnedReward needs flat (1-d) observation and action spaces")
        _check_dims(model, obs_shape[0], act_shape[0])
        self._low, self._high = env.action_space.low, env.action_space.high
        self.model = model
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict]:
        obs, info = self.env.reset(**kwargs)
        self._obs = np.asarray(obs, np.float32)
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        if self._obs is None:
            raise PrefDataError("LearnedReward: step before reset")
        acted_in = self._obs
        obs, reward, terminated, truncated, info = self.env.step(action)
        executed = np.clip(np.asarray(action, np.float32), self._low, self._high)  # what a Box env acts
        learned = float(self.model.predict(acted_in[None], executed[None])[0])
        self._obs = np.asarray(obs, np.float32)
        return obs, learned, terminated, truncated, {**info, "true_reward": float(reward)}


def VecLearnedReward(venv: Any, model: RewardModelProtocol) -> Any:
    """A Stable-Baselines3 ``VecEnv`` with each step's rewards replaced by ``model``'s, all
    environments in one prediction; the true rewards in each ``info["true_reward"]``. Needs
    ``stable-baselines3`` (``pip install prefdata[sb3]``)."""
    try:
        from stable_baselines3.common.vec_env import VecEnvWrapper
    except ImportError:
        raise PrefDataError("VecLearnedReward needs stable-baselines3: pip install 'prefdata[sb3]'") from None

    class _VecLearnedReward(VecEnvWrapper):
        def __init__(self) -> None:
            super().__init__(venv)
            obs_shape: tuple = tuple(venv.observation_space.shape or ())
            act_shape: tuple = tuple(venv.action_space.shape or ())
            if len(obs_shape) != 1 or len(act_shape) != 1:
                raise PrefDataError("VecLearnedReward needs flat (1-d) observation and action spaces")
            _check_dims(model, obs_shape[0], act_shape[0])
            self._obs: np.ndarray | None = None
            self._actions: np.ndarray | None = None

        def reset(self) -> Any:
            obs = self.venv.reset()
            self._obs = np.asarray(obs, np.float32)
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = np.asarray(actions, np.float32)
            self.venv.step_async(actions)

        def step_wait(self) -> Any:
            if self._obs is None or self._actions is None:
                raise PrefDataError("VecLearnedReward: step before reset")
            obs, rewards, dones, infos = self.venv.step_wait()
            learned = np.asarray(model.predict(self._obs, np.clip(self._actions, -1.0, 1.0)), np.float32)
            for info, r in zip(infos, rewards):
                info["true_reward"] = float(r)
            self._obs = np.asarray(obs, np.float32)  # after an episode's end: the next episode's first
            return obs, learned, dones, infos

    return _VecLearnedReward()
