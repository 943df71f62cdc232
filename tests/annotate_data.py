"""Small walker datasets with physics for the annotation tests: dm_control walker, random actions."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")

import numpy as np  # noqa: E402

from prefdata.episodes import Episode, EpisodeSet  # noqa: E402


class WalkerSource:
    """An episode source (prefdata.sources protocol) of short random-action walker episodes that
    record the physics state per step, as the simulator rollouts do."""

    name = "walker"
    domain = "dmc"
    episode_length = 40
    default_segment_length = 8

    def __init__(self) -> None:
        from dm_control import suite

        self._env = suite.load("walker", "walk", task_kwargs={"random": 0})
        spec = self._env.observation_spec()
        self._keys = list(spec)
        self.obs_dim = int(sum(np.prod(v.shape) for v in spec.values()))
        self.act_dim = int(self._env.action_spec().shape[0])

    @property
    def env_id(self) -> str:
        return "walker-walk"

    @property
    def obs_keys(self) -> list[str]:
        return self._keys

    def describe(self) -> dict:
        return {"kind": "test", "env": "walker-walk", "policy": "uniform random actions"}

    def episodes(self, n: int, seed: int, split: str = "pool", progress: bool = False) -> EpisodeSet:
        from dm_control import suite

        rng = np.random.default_rng(seed)
        out = []
        for e in range(n):
            env = suite.load("walker", "walk", task_kwargs={"random": int(rng.integers(2**31))})
            env.reset()
            obs, act, rew, phys = [], [], [], []
            for _ in range(self.episode_length):
                a = rng.uniform(-1, 1, self.act_dim)
                ts = env.step(a)
                obs.append(np.concatenate([np.ravel(ts.observation[k]) for k in self._keys]))
                act.append(a)
                rew.append(ts.reward)
                phys.append(np.concatenate([env.physics.data.qpos, env.physics.data.qvel]))
            out.append(Episode(obs=np.array(obs, np.float32), act=np.array(act, np.float32),
                               reward=np.array(rew, np.float32), success=None, physics=np.array(phys),
                               source_policy="random", source_seed=e))
        m = self._env.physics.model
        return EpisodeSet.from_episodes(out, {"domain": "dmc", "env": "walker", "env_id": "walker-walk",
                                              "nq": int(m.nq), "nv": int(m.nv)})


def walker_queries(path, n_pairs: int = 4, teacher: str | None = "oracle", seed: int = 0, force: bool = False):
    """Write a query dataset of ``n_pairs`` walker queries (segments of 8 steps) to ``path``."""
    from prefdata.annotate.queries import PairsConfig, make_pairs
    from prefdata.teachers import Annotator, parse_teacher

    annotators = [Annotator(teacher, parse_teacher(teacher))] if teacher else []
    config = PairsConfig(n_pairs=n_pairs, annotators=annotators, n_pool_episodes=2, n_heldout=1, seed=seed)
    return make_pairs(WalkerSource(), config, path, force=force)
