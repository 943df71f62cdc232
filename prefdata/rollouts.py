"""Rollouts of policy snapshots into EpisodeSets, and the simulator episode source behind ``--env``.

A pool mixes *behaviours*: the zoo's snapshots of the task (from the untrained actor to the best),
each with a little Gaussian action noise, a uniform-random policy, and for Meta-world the task's
scripted expert with light and heavy noise. Episode ``i`` of a split uses behaviour ``i mod B``, so
any number of episodes covers the spread from bad to good, and its simulator seed and noise are a
pure function of (seed, i): the same seed gives the same episodes.

Policies run forward in numpy (``prefdata.policy``), one step at a time; that costs ~20 us against a
simulator step of 100-300 us (see benchmarks/rollout_speed.py).
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.envs import EnvSpec, env_spec, make_env
from prefdata.episodes import Episode, EpisodeSet
from prefdata.policy import NumpyPolicy, load_snapshot

ActFn = Callable[[np.ndarray, np.random.Generator], np.ndarray]


@dataclass
class Behaviour:
    """A way of acting: ``act(obs (obs_dim,), rng) -> action (act_dim,)`` before noise, plus
    Gaussian action noise of std ``noise`` (then clipped to [-1, 1])."""

    name: str
    act: ActFn
    noise: float = 0.0
    info: dict = field(default_factory=dict)

    @property
    def label(self) -> str:
        return self.name if self.noise == 0 else f"{self.name}+noise{self.noise:g}"


def random_behaviour(act_dim: int) -> Behaviour:
    return Behaviour("random", lambda obs, rng: rng.uniform(-1.0, 1.0, act_dim), info={"kind": "uniform"})


def snapshot_behaviour(policy: NumpyPolicy, noise: float = 0.0) -> Behaviour:
    info = {"kind": "snapshot", **{k: policy.meta[k] for k in ("train_step", "eval_return", "eval_success")
                                   if policy.meta and k in policy.meta}}
    return Behaviour(policy.name, lambda obs, rng: policy.act(obs), noise, info)


def expert_behaviour(spec: EnvSpec, noise: float) -> Behaviour:
    """Meta-world's own scripted policy for the task (it reads the 39-d observation)."""
    import metaworld.policies as mw_policies

    cls_name = "Sawyer" + "".join(w.capitalize() for w in spec.name.split("-")) + "V3Policy"
    expert = getattr(mw_policies, cls_name)()

    def act(obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        # The scripted policies warn when their gains exceed the action range; the env clips anyway.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            return np.asarray(expert.get_action(obs), dtype=np.float64)

    return Behaviour("expert", act, noise, {"kind": "metaworld-scripted", "class": cls_name})


def check_policy_fits(policy: NumpyPolicy, env) -> None:
    if policy.obs_dim != env.obs_dim or policy.act_dim != env.act_dim:
        raise PrefDataError(f"policy {policy.name} maps obs_dim {policy.obs_dim} -> act_dim {policy.act_dim}, "
                            f"but {env.spec.name} has obs_dim {env.obs_dim}, act_dim {env.act_dim}")
    if policy.meta and policy.meta.get("env") not in (None, env.spec.name):
        raise PrefDataError(f"policy {policy.name} was trained on {policy.meta['env']}, not {env.spec.name}")


def rollout(env, behaviour: Behaviour, seed: int, record_physics: bool = True) -> Episode:
    """One full episode. obs[t] is the observation the action act[t] was taken in, reward[t] and
    success[t] what that step returned, physics[t] the state obs[t] was read from (None unless
    ``record_physics``)."""
    T = env.spec.episode_length
    rng = np.random.default_rng(seed)
    obs = np.empty((T, env.obs_dim), np.float32)
    act = np.empty((T, env.act_dim), np.float32)
    reward = np.empty(T, np.float32)
    success = np.empty(T, bool)
    o = env.reset(seed)
    physics = np.empty((T, env.physics_width), np.float64) if record_physics else None
    for t in range(T):
        obs[t] = o
        if physics is not None:
            env.physics_into(physics[t])
        a = behaviour.act(o, rng)
        if behaviour.noise:
            a = a + behaviour.noise * rng.standard_normal(env.act_dim)
        # np.clip's dispatch costs more than the arithmetic on six numbers; the result is the same.
        np.minimum(np.maximum(a, -1.0, out=act[t]), 1.0, out=act[t])
        o, reward[t], success[t] = env.step(act[t])
    return Episode(obs, act, reward, success if env.spec.domain == "metaworld" else None, physics,
                   behaviour.label, seed)


def collect(env, behaviours: Sequence[Behaviour], n: int, seed: int, progress: bool = False,
            desc: str = "episodes", record_physics: bool = True,
            assign: Callable[[int], int] | None = None) -> EpisodeSet:
    """``n`` episodes, episode ``i`` from behaviour ``assign(i)`` (default ``i mod len(behaviours)``)
    with seed f(seed, i)."""
    from tqdm import tqdm

    if n < 1:
        raise PrefDataError(f"need n >= 1 episodes, got {n}")
    episodes = []
    for i in tqdm(range(n), disable=not progress, desc=desc, unit="ep"):
        episode_seed = int(np.random.SeedSequence([seed, i]).generate_state(1)[0])
        which = i % len(behaviours) if assign is None else assign(i)
        episodes.append(rollout(env, behaviours[which], episode_seed, record_physics))
    return EpisodeSet.from_episodes(episodes, physics_layout=env.physics_layout if record_physics else None)


def zoo_dir() -> Path:
    """The snapshots shipped inside the package (prefdata/zoo)."""
    return Path(str(resources.files("prefdata") / "zoo"))


def zoo_snapshots(env_name: str, directory: str | Path | None = None) -> list[Path]:
    """The snapshot files of a task in the zoo index (``index.json``), in training order."""
    directory = Path(directory) if directory else zoo_dir()
    index_path = directory / "index.json"
    if not index_path.exists():
        return []
    try:
        index = json.loads(index_path.read_text())
    except json.JSONDecodeError as e:
        raise PrefDataError(f"zoo index {index_path} is broken ({e})") from None
    return [directory / s["file"] for s in index.get(env_name, [])]


POOL_MIXES = ("uniform", "medium-replay", "medium-replay+expert", "medium+expert")
"""How a pool's episodes are shared among its behaviours (``SimulatorSource.mix``, ``--pool-mix``)."""
MEDIUM = 0.5
"""A snapshot belongs to ``medium-replay`` when its recorded return is at most this share of the best's."""
EXPERT_SHARE = 0.1
"""Share of ``medium-replay+expert``'s (and ``medium+expert``'s) episodes that come from the best snapshot, by default."""
EXPERT_MIXES = ("medium-replay+expert", "medium+expert")


@dataclass
class SimulatorSource:
    """An episode source (see prefdata.sources) for one of the nine tasks.

    ``snapshots``: snapshot files (default: the zoo's for this task). ``noise``: action-noise std on
    the snapshots. ``random``: include a uniform-random behaviour. ``expert_noise``: Meta-world only,
    the scripted expert at each of these noise levels (empty: no expert). ``mix``: ``uniform`` (every
    behaviour in turn), ``medium-replay`` (D4RL's idea: only the uniform-random behaviour and the
    snapshots whose recorded return is at most ``MEDIUM`` of the best snapshot's, in turn: what a
    training run collected before it reached a medium policy) or ``medium-replay+expert`` (the same,
    with every tenth episode from the best snapshot: a pool in which the reward must find the few
    good episodes) or ``medium+expert`` (D4RL's medium-expert: one medium policy, the best snapshot
    at or below ``MEDIUM`` of the best's return, and the best snapshot's share of episodes).
    """

    env: str
    snapshots: Sequence[str | Path] | None = None
    noise: float = 0.1
    random: bool = True
    expert_noise: Sequence[float] = (0.1, 0.5)
    mix: str = "uniform"
    expert_share: float = EXPERT_SHARE
    """``medium-replay+expert`` and ``medium+expert`` only: the share of episodes from the best snapshot, 1 / k
    for an integer k >= 2 (D4RL's medium-expert is half and half: 0.5)."""

    def __post_init__(self) -> None:
        self.spec = env_spec(self.env)
        self.name = self.spec.name
        self.domain = self.spec.domain
        self.episode_length = self.spec.episode_length
        self.default_segment_length = self.spec.default_segment_length
        # About 100k steps of pool: B-Pref draws its queries from a replay buffer of that order, and
        # collecting it takes well under a minute on one core.
        self.default_pool_episodes = 100_000 // self.episode_length
        self._sim = make_env(self.env)
        self.obs_dim, self.act_dim = self._sim.obs_dim, self._sim.act_dim
        if self.mix not in POOL_MIXES:
            raise PrefDataError(f"pool mix must be one of {', '.join(POOL_MIXES)}, got {self.mix!r}")
        period = 1 / self.expert_share if self.expert_share > 0 else math.inf
        if not (period >= 2 and abs(period - round(period)) < 1e-9):
            raise PrefDataError(f"expert_share must be 1 / k for an integer k >= 2 (0.5, 0.25, 0.1, ...), got {self.expert_share}")
        if self.expert_share != EXPERT_SHARE and self.mix not in EXPERT_MIXES:
            raise PrefDataError("expert_share is a setting of the medium-replay+expert and medium+expert pool mixes")
        self.behaviours = self._behaviours()
        self._assign = None if self.mix == "uniform" else self._mixed()

    def _mixed(self) -> Callable[[int], int]:
        """Keep the behaviours of the mix (``self.behaviours`` becomes them) and return the episode
        assignment: the low behaviours in turn, and with ``+expert`` episode i from the best snapshot
        when i % 10 == 9."""
        snapshots = [b for b in self.behaviours if b.info.get("kind") == "snapshot"]
        if any("eval_return" not in b.info for b in snapshots) or not snapshots:
            raise PrefDataError(f"{self.name}: pool mix {self.mix} needs snapshots that record their eval_return")
        best = max(snapshots, key=lambda b: b.info["eval_return"])
        top = best.info["eval_return"]
        low = [b for b in self.behaviours
               if b.info.get("kind") == "uniform" or (b in snapshots and b.info["eval_return"] <= MEDIUM * top)]
        if not low:
            raise PrefDataError(f"{self.name}: pool mix {self.mix}: no behaviour at or below {MEDIUM:g} of the best return")
        if self.mix == "medium+expert":  # D4RL's medium-expert: one medium policy, the best of those at or below MEDIUM
            medium = [b for b in low if b in snapshots]
            if not medium:
                raise PrefDataError(f"{self.name}: pool mix {self.mix}: no snapshot at or below {MEDIUM:g} of the best return")
            low = [max(medium, key=lambda b: b.info["eval_return"])]
        if self.mix == "medium-replay":
            self.behaviours = low
            return lambda i: i % len(low)
        self.behaviours = [*low, best]
        period = round(1 / self.expert_share)

        def assign(i: int) -> int:
            if i % period == period - 1:
                return len(low)
            return (i - i // period) % len(low)

        return assign

    def _behaviours(self) -> list[Behaviour]:
        files = list(self.snapshots) if self.snapshots is not None else zoo_snapshots(self.name)
        out = []
        for f in files:
            policy = load_snapshot(f)
            check_policy_fits(policy, self._sim)
            out.append(snapshot_behaviour(policy, self.noise))
        if self.random:
            out.append(random_behaviour(self.act_dim))
        if self.domain == "metaworld":
            out.extend(expert_behaviour(self.spec, s) for s in self.expert_noise)
        if not out:
            raise PrefDataError(f"{self.name}: no behaviour to roll out (no snapshots, no random policy)")
        return out

    @property
    def env_id(self) -> str:
        return self.spec.env_id

    @property
    def obs_keys(self) -> list[str]:
        return list(self._sim.obs_keys)

    def describe(self) -> dict:
        d = {"kind": "simulator", "env": self.name, "env_id": self.env_id, "domain": self.domain,
             "episode_length": self.episode_length, "obs_dim": self.obs_dim, "act_dim": self.act_dim,
             "behaviours": [{"label": b.label, "noise": b.noise, **b.info} for b in self.behaviours],
             "assignment": "episode i uses behaviour i mod len(behaviours); seed = SeedSequence([seed, i])"}
        if self.mix in EXPERT_MIXES:
            k = round(1 / self.expert_share)
            d["assignment"] = (f"episode i uses the last behaviour (the best snapshot) when i % {k} == {k - 1}, else behaviour "
                               f"(i - i // {k}) mod (len(behaviours) - 1); seed = SeedSequence([seed, i])")
        if self.mix != "uniform":  # a uniform pool's description (and so its cached files' keys) stays as it was
            d["mix"] = self.mix
        if self.expert_share != EXPERT_SHARE:
            d["expert_share"] = self.expert_share
        return d

    def episodes(self, n: int, seed: int, split: str = "pool", progress: bool = False) -> EpisodeSet:
        """Only the pool records physics: rendering (``prefdata annotate``) shows pool segments, and
        no command reads the held-out episodes' physics (docs/format.md)."""
        return collect(self._sim, self.behaviours, n, seed, progress, desc=f"{self.name} {split}",
                       record_physics=split == "pool", assign=self._assign)
