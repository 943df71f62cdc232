"""The paper's nine tasks behind one small interface: ``make_env(name)`` -> a seeded simulator.

DMControl (walker-walk, cheetah-run, quadruped-walk; 1000-step episodes) is loaded with
``dm_control.suite`` and its OrderedDict observation is flattened in dm_control's own key order (as
B-Pref and jaxrl do; gymnasium's Dict space would sort the keys). Meta-world v3 (six tasks; 500-step
episodes) is built with ``gymnasium.make("Meta-World/MT1", ...)`` and stepped unwrapped: the MT1
wrapper picks the next task from an RNG that ``reset(seed=...)`` does not touch, so the episode seed
picks the task (goal and object placement) itself and a seed reproduces an episode exactly.

Per step a simulator also reports its physics state (qpos, qvel, and for Meta-world the mocap pose
that drives the gripper), so that another tool can render any stored step with ``mj_forward``. Meta-world places the task's
objects by editing the model at reset, so a renderer first resets with the episode's seed.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from prefdata.common.errors import PrefDataError


@dataclass(frozen=True)
class EnvSpec:
    """A task: its short name, full id, simulator family and episode length."""

    name: str
    env_id: str
    domain: str
    episode_length: int
    default_segment_length: int


ENVS: dict[str, EnvSpec] = {
    spec.name: spec for spec in [
        EnvSpec("walker", "walker-walk", "dmc", 1000, 50),
        EnvSpec("cheetah", "cheetah-run", "dmc", 1000, 50),
        EnvSpec("quadruped", "quadruped-walk", "dmc", 1000, 50),
        EnvSpec("window-open", "window-open-v3", "metaworld", 500, 25),
        EnvSpec("door-unlock", "door-unlock-v3", "metaworld", 500, 25),
        EnvSpec("button-press", "button-press-v3", "metaworld", 500, 25),
        EnvSpec("door-open", "door-open-v3", "metaworld", 500, 25),
        EnvSpec("drawer-open", "drawer-open-v3", "metaworld", 500, 25),
        EnvSpec("sweep-into", "sweep-into-v3", "metaworld", 500, 25),
    ]
}


def env_names() -> list[str]:
    """Short names of the nine tasks, DMControl first."""
    return list(ENVS)


def env_spec(name: str) -> EnvSpec:
    """The spec for a short name (``walker``) or full id (``walker-walk``, ``door-open-v3``)."""
    for spec in ENVS.values():
        if name in (spec.name, spec.env_id):
            return spec
    known = ", ".join(f"{s.name} ({s.env_id})" for s in ENVS.values())
    raise PrefDataError(f"unknown env {name!r}; known envs: {known}")


class Simulator(Protocol):
    """One seeded task instance.

    ``reset(seed) -> obs (obs_dim,) float32``; ``step(action (act_dim,)) -> (obs, reward, success)``;
    ``physics_state() -> (P,) float64`` laid out as ``physics_layout`` describes;
    ``physics_into(row (P,) float64)`` writes the same state into a row the caller owns.
    """

    spec: EnvSpec
    obs_dim: int
    act_dim: int
    obs_keys: list[str]
    physics_layout: dict
    physics_width: int

    def reset(self, seed: int) -> np.ndarray: ...

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool]: ...

    def physics_state(self) -> np.ndarray: ...

    def physics_into(self, row: np.ndarray) -> None: ...


class _DirectStep:
    """Walker's and cheetah's step without dm_control's per-step name lookups.

    ``dm_control``'s ``Environment.step`` sets the control, steps the physics, then builds the
    reward and observation through named indexing (``physics.named.data.xmat['torso', 'zz']``),
    which costs more than the physics itself on these small models. This does the same with the
    indices looked up once: the same control write, the same MuJoCo calls ``physics.step`` makes
    (its legacy step: ``mj_step2``, ``mj_step`` for the other sub-steps, ``mj_step1``) with its check
    for an invalid state (a new MuJoCo warning raises dm_control's ``PhysicsError``), and the same
    arithmetic as ``rewards.tolerance`` on the same float64 values (its one transcendental, the
    gaussian's ``np.exp``, through numpy as there), without that function's array dispatch; so
    observation and reward are equal bit for bit (``tests/test_envs.py`` steps both side by side).
    Other tasks keep dm_control's path.
    """

    def __init__(self, env, name: str):
        import mujoco
        from dm_control.suite import cheetah, walker

        physics = env.physics
        self._physics = physics
        self._data = physics.data
        self._n_sub_steps = int(env._n_sub_steps)
        # physics.step's legacy path, as dm_control takes it for these tasks (Euler integration)
        self._mujoco = mujoco
        self._ptrs = (physics.model.ptr, physics.data.ptr)
        self._legacy = bool(physics.legacy_step) and (
            physics.model.opt.integrator != mujoco.mjtIntegrator.mjINT_RK4.value)
        self._warnings = physics.data.warning.number
        self._warnings_before = np.empty_like(self._warnings)
        self._gaussian_scale = np.sqrt(-2 * np.log(0.1))  # rewards.tolerance's default value_at_margin
        self._speed = int(physics.model.sensor_adr[physics.model.name2id("torso_subtreelinvel", "sensor")])
        self._name = name
        self._run = float(cheetah._RUN_SPEED)
        if name == "walker":
            self._torso = int(physics.model.name2id("torso", "body"))
            self._stand = float(walker._STAND_HEIGHT)
            self._move = float(env.task._move_speed)

    def _physics_step(self) -> None:
        """dm_control's ``Physics.step(n)`` for a legacy-step, non-RK4 model, and its invalid-state check."""
        if not self._legacy:
            self._physics.step(self._n_sub_steps)
            return
        mujoco, (model, data), n = self._mujoco, self._ptrs, self._n_sub_steps
        np.copyto(self._warnings_before, self._warnings)
        mujoco.mj_step2(model, data)
        if n > 1:
            mujoco.mj_step(model, data, n - 1)
        mujoco.mj_step1(model, data)
        new = self._warnings > self._warnings_before
        if new.any():
            from dm_control.rl import control

            names = np.compress(new, list(mujoco.mjtWarning.__members__))
            raise control.PhysicsError(f"Physics state is invalid. Warning(s) raised: {', '.join(names)}")

    def _above(self, x: float, lower: float, margin: float) -> float:
        """``rewards.tolerance(x, bounds=(lower, inf), margin)`` (gaussian, value 0.1 at the margin)."""
        if x >= lower:
            return 1.0
        t = (lower - x) / margin * self._gaussian_scale
        return float(np.exp(-0.5 * (t * t)))

    @staticmethod
    def _above_linear(x: float, lower: float, margin: float, value_at_margin: float) -> float:
        """``rewards.tolerance(x, bounds=(lower, inf), margin, value_at_margin, sigmoid="linear")``."""
        if x >= lower:
            return 1.0
        scaled = (lower - x) / margin * (1 - value_at_margin)
        return 1 - scaled if abs(scaled) < 1 else 0.0

    through_dm_control = False
    """True: the step of before 2026-12-24, through ``physics.step`` and ``rewards.tolerance`` (the
    baseline of ``benchmarks/rollout_speed.py``; the same values, ``tests/test_envs.py``)."""

    def _reference_step(self, action: np.ndarray) -> tuple[np.ndarray, float]:
        from dm_control.utils.rewards import tolerance

        data = self._data
        np.copyto(data.ctrl, action)
        self._physics.step(self._n_sub_steps)
        speed = data.sensordata[self._speed]
        if self._name == "walker":
            height = data.xpos[self._torso, 2]
            standing = tolerance(height, bounds=(self._stand, float("inf")), margin=self._stand / 2)
            upright = (1 + data.xmat[self._torso, 8]) / 2
            move = tolerance(speed, bounds=(self._move, float("inf")), margin=self._move / 2, value_at_margin=0.5,
                             sigmoid="linear")
            reward = (3 * standing + upright) / 4 * (5 * move + 1) / 6
            obs = np.concatenate([data.xmat[1:, [0, 2]].ravel(), [height], data.qvel])
        else:
            reward = tolerance(speed, bounds=(self._run, float("inf")), margin=self._run, value_at_margin=0,
                               sigmoid="linear")
            obs = np.concatenate([data.qpos[1:], data.qvel])
        return obs.astype(np.float32), float(reward)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float]:
        if self.through_dm_control:
            return self._reference_step(action)
        data = self._data
        np.copyto(data.ctrl, action)  # base.Task.before_step: physics.set_control(action)
        self._physics_step()
        speed = float(data.sensordata[self._speed])
        if self._name == "walker":
            height = data.xpos[self._torso, 2]
            standing = self._above(float(height), self._stand, self._stand / 2)
            upright = (1 + data.xmat[self._torso, 8]) / 2
            stand_reward = (3 * standing + upright) / 4
            move_reward = self._above_linear(speed, self._move, self._move / 2, 0.5)
            reward = stand_reward * (5 * move_reward + 1) / 6
            obs = np.concatenate([data.xmat[1:, [0, 2]].ravel(), [height], data.qvel])
        else:  # cheetah
            reward = self._above_linear(speed, self._run, self._run, 0)
            obs = np.concatenate([data.qpos[1:], data.qvel])
        return obs.astype(np.float32), float(reward)


class DMCSimulator:
    """A dm_control suite task; observation keys flattened in the task's own order."""

    def __init__(self, spec: EnvSpec):
        from dm_control import suite

        self.spec = spec
        domain, task = spec.env_id.split("-")
        self._env = suite.load(domain, task, task_kwargs={"random": 0})
        obs_spec = self._env.observation_spec()
        self._keys = list(obs_spec)
        sizes = [int(np.prod(obs_spec[k].shape)) for k in self._keys]
        self.obs_keys = [f"{k}[{n}]" for k, n in zip(self._keys, sizes)]
        self.obs_dim = int(sum(sizes))
        self.act_dim = int(self._env.action_spec().shape[0])
        model = self._env.physics.model
        self.physics_layout = {"domain": "dmc", "env": spec.name, "env_id": spec.env_id,
                               "nq": int(model.nq), "nv": int(model.nv),
                               "columns": "qpos (nq) then qvel (nv)"}
        self.physics_width = int(model.nq + model.nv)
        # walker-walk and cheetah-run step directly; the episode's time limit is the caller's (rollouts
        # stop at episode_length), since the direct step does not count steps as dm_control's does.
        self._direct = _DirectStep(self._env, spec.name) if spec.env_id in ("walker-walk", "cheetah-run") else None

    def _flat(self, observation) -> np.ndarray:
        # One cast after the concatenation instead of one per key: the same float32 values, less per-step work.
        return np.concatenate([np.ravel(observation[k]) for k in self._keys]).astype(np.float32)

    def reset(self, seed: int) -> np.ndarray:
        # The task draws its initial state from task.random; re-seeding it in place is cheaper
        # than reloading the suite task for every episode.
        self._env.task.random.seed(seed % 2**32)
        return self._flat(self._env.reset().observation)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool]:
        if self._direct is not None:
            obs, reward = self._direct.step(action)
            return obs, reward, False
        ts = self._env.step(action)
        return self._flat(ts.observation), float(ts.reward or 0.0), False

    def physics_state(self) -> np.ndarray:
        row = np.empty(self.physics_width, np.float64)
        self.physics_into(row)
        return row

    def physics_into(self, row: np.ndarray) -> None:
        data = self._env.physics.data
        nq = len(data.qpos)
        row[:nq] = data.qpos
        row[nq:] = data.qvel


class MetaWorldSimulator:
    """A Meta-world v3 MT1 task; the seed selects one of its 50 task variants and seeds the reset."""

    def __init__(self, spec: EnvSpec):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import gymnasium as gym
            import metaworld  # noqa: F401  (registers the Meta-World/* ids)

            wrapped = gym.make("Meta-World/MT1", env_name=spec.env_id, seed=0)
        self.spec = spec
        # Meta-world's env, below gymnasium's wrappers, has attributes the Env type does not declare.
        env: Any = wrapped
        while not hasattr(env, "tasks"):
            env = env.env
        self._tasks = list(env.tasks)
        unwrapped: Any = wrapped.unwrapped
        self._env = unwrapped
        self.obs_dim = int(unwrapped.observation_space.shape[0])
        self.act_dim = int(unwrapped.action_space.shape[0])
        self.obs_keys = [f"metaworld[{self.obs_dim}]"]
        model = unwrapped.model
        self.physics_layout = {"domain": "metaworld", "env": spec.name, "env_id": spec.env_id,
                               "nq": int(model.nq), "nv": int(model.nv), "nmocap": int(model.nmocap),
                               "columns": "qpos (nq), qvel (nv), mocap_pos (nmocap x 3), "
                                          "mocap_quat (nmocap x 4, wxyz)",
                               "setup": "Meta-world moves the task's objects in the model at reset: call "
                                        "prefdata.envs.make_env(env).reset(source_seed) of the step's episode "
                                        "before setting the state, then mj_forward"}
        self.physics_width = int(model.nq + model.nv + 7 * model.nmocap)

    def reset(self, seed: int) -> np.ndarray:
        self._env.set_task(self._tasks[seed % len(self._tasks)])
        obs, _ = self._env.reset(seed=seed % 2**32)
        return np.asarray(obs, dtype=np.float32)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool]:
        obs, reward, _, _, info = self._env.step(np.asarray(action, dtype=np.float32))
        return np.asarray(obs, dtype=np.float32), float(reward), bool(info["success"])

    def physics_state(self) -> np.ndarray:
        row = np.empty(self.physics_width, np.float64)
        self.physics_into(row)
        return row

    def physics_into(self, row: np.ndarray) -> None:
        data = self._env.data
        a = len(data.qpos)
        b = a + len(data.qvel)
        c = b + data.mocap_pos.size
        row[:a] = data.qpos
        row[a:b] = data.qvel
        row[b:c] = data.mocap_pos.ravel()
        row[c:] = data.mocap_quat.ravel()

    @property
    def unwrapped(self):
        """The Meta-world env itself (the scripted expert policies read its observation)."""
        return self._env


def make_env(name: str) -> DMCSimulator | MetaWorldSimulator:
    """A simulator for a short name or full id; raises PrefDataError for an unknown one."""
    spec = env_spec(name)
    # Without a display dm_control warns about GLFW at import; rendering is not needed here.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return DMCSimulator(spec) if spec.domain == "dmc" else MetaWorldSimulator(spec)
