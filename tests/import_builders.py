"""Small files in the exact layouts of other projects, for the importer tests.

Nothing here uses prefdata: the expected values the tests compare against are computed from
these builders' own arrays.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import pickle
import sys
import types
from pathlib import Path

import h5py
import numpy as np
import pytest


def upstream_fixtures() -> Path:
    """The real label files of other projects, kept in tests/fixtures/upstream so that a fresh clone
    tests its importers alone."""
    return Path(__file__).resolve().parent / "fixtures" / "upstream"


def d4rl_arrays(lengths, terminal_ends, obs_dim=2, act_dim=1, seed=0):
    """Episodes of the given lengths; episode e ends with a terminal when terminal_ends[e], else a
    timeout. observations[:, 0] is the raw step index, so a segment's steps can be read off it."""
    rng = np.random.default_rng(seed)
    N = int(sum(lengths))
    ends = np.cumsum(lengths) - 1
    terminals = np.zeros(N, bool)
    timeouts = np.zeros(N, bool)
    terminals[ends[np.asarray(terminal_ends, bool)]] = True
    timeouts[ends[~np.asarray(terminal_ends, bool)]] = True
    obs = rng.standard_normal((N, obs_dim)).astype(np.float32)
    obs[:, 0] = np.arange(N)
    return {"observations": obs, "actions": rng.standard_normal((N, act_dim)).astype(np.float32),
            "rewards": rng.random(N).astype(np.float32), "terminals": terminals, "timeouts": timeouts}


def write_d4rl(path: Path, arrays: dict, column_rewards: bool = False, timeouts: bool = True) -> Path:
    with h5py.File(path, "w") as f:
        for key, value in arrays.items():
            if key == "timeouts" and not timeouts:
                continue
            if column_rewards and key in ("rewards", "terminals"):
                value = value[:, None]
            f.create_dataset(key, data=value)
        f.create_dataset("infos/qpos", data=np.zeros((len(arrays["rewards"]), 3)))
        f.create_group("metadata").attrs["algorithm"] = "test"
    return path


def reference_qlearning(arrays: dict, max_episode_steps: int | None = None) -> dict:
    """d4rl.qlearning_dataset written out step by step (terminate_on_end=False)."""
    N = len(arrays["rewards"])
    out = {"observations": [], "actions": [], "rewards": [], "raw": []}
    episode_step = 0
    for i in range(N - 1):
        done = bool(arrays["terminals"][i])
        if "timeouts" in arrays and max_episode_steps is None:
            final = bool(arrays["timeouts"][i])
        else:
            final = episode_step == max_episode_steps - 1
        if final:
            episode_step = 0
            continue
        if done or final:
            episode_step = 0
        out["observations"].append(arrays["observations"][i])
        out["actions"].append(arrays["actions"][i])
        out["rewards"].append(arrays["rewards"][i])
        out["raw"].append(i)
        episode_step += 1
    return {k: np.asarray(v) for k, v in out.items()}


def dump(obj, path: Path) -> Path:
    with open(path, "wb") as f:
        pickle.dump(obj, f, protocol=4)
    return path


def write_pt(folder: Path, idx1, idx2, labels, q: int | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    suffix = f"num{len(idx1)}" + (f"_q{q}" if q else "")
    dump(np.asarray(idx1, np.int32), folder / f"indices_{suffix}")
    dump(np.asarray(idx2, np.int32), folder / f"indices_2_{suffix}")
    dump([int(v) for v in labels], folder / "label_human")
    return folder


def write_unirlhf(folder: Path, kind: str, idx1, idx2, labels, L: int, uuid: str, env: str = "test-v2") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    suffix = f"domain_mujoco_env_{env}_num_{len(labels)}_len_{L}_{uuid}.pkl"
    dump(np.asarray(labels), folder / f"{kind}_{suffix}")
    dump(np.asarray(idx1, np.int64), folder / f"indices_1_{suffix}")
    dump(np.asarray(idx2, np.int64), folder / f"indices_2_{suffix}")
    return folder


class CommandPayload:
    """Pickles to a call of os.system: loading it with plain pickle would run the command."""

    def __init__(self, command: str):
        self.command = command

    def __reduce__(self):
        return os.system, (self.command,)


@contextlib.contextmanager
def fake_imitation():
    """Modules named like imitation's, holding classes with its field names, so pickles get the
    exact global names imitation writes. Removed again afterwards."""
    types_mod = types.ModuleType("imitation.data.types")
    pc_mod = types.ModuleType("imitation.algorithms.preference_comparisons")

    @dataclasses.dataclass(frozen=True)
    class TrajectoryWithRew:
        obs: np.ndarray
        acts: np.ndarray
        infos: np.ndarray | None
        terminal: bool
        rews: np.ndarray

    class PreferenceDataset:
        def __init__(self, max_size=None):
            self.fragments1, self.fragments2 = [], []
            self.max_size = max_size
            self.preferences = np.array([])

    TrajectoryWithRew.__module__ = types_mod.__name__
    TrajectoryWithRew.__qualname__ = "TrajectoryWithRew"
    PreferenceDataset.__module__ = pc_mod.__name__
    PreferenceDataset.__qualname__ = "PreferenceDataset"
    types_mod.TrajectoryWithRew = TrajectoryWithRew
    pc_mod.PreferenceDataset = PreferenceDataset
    names = ["imitation", "imitation.data", "imitation.algorithms", types_mod.__name__, pc_mod.__name__]
    saved = {n: sys.modules.get(n) for n in names}
    for n in names[:3]:
        sys.modules[n] = types.ModuleType(n)
    sys.modules[types_mod.__name__] = types_mod
    sys.modules[pc_mod.__name__] = pc_mod
    try:
        yield TrajectoryWithRew, PreferenceDataset
    finally:
        for n, m in saved.items():
            if m is None:
                sys.modules.pop(n, None)
            else:
                sys.modules[n] = m


def write_imitation(path: Path, n: int, T: int, obs_dim: int = 3, act_dim: int = 2, seed: int = 0) -> dict:
    """A pickled imitation PreferenceDataset of n pairs of T-step fragments; returns its arrays."""
    rng = np.random.default_rng(seed)
    obs = rng.standard_normal((n, 2, T + 1, obs_dim))
    acts = rng.standard_normal((n, 2, T, act_dim)).astype(np.float32)
    rews = rng.standard_normal((n, 2, T))
    prefs = rng.choice([0.0, 0.5, 1.0], size=n)
    with fake_imitation() as (Traj, Dataset):
        ds = Dataset(max_size=100)
        for i in range(n):
            ds.fragments1.append(Traj(obs=obs[i, 0], acts=acts[i, 0], infos=np.array([{}] * T), terminal=False,
                                      rews=rews[i, 0]))
            ds.fragments2.append(Traj(obs=obs[i, 1], acts=acts[i, 1], infos=None, terminal=True, rews=rews[i, 1]))
        ds.preferences = prefs
        dump(ds, path)
    return {"obs": obs, "acts": acts, "rews": rews, "preferences": prefs}


def write_ipl(path: Path, n: int, L: int, obs_dim: int = 3, act_dim: int = 2, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    arrays = {"obs_1": rng.standard_normal((n, L, obs_dim)), "obs_2": rng.standard_normal((n, L, obs_dim)),
              "action_1": rng.standard_normal((n, L, act_dim)), "action_2": rng.standard_normal((n, L, act_dim)),
              "label": rng.choice([0.0, 0.5, 1.0], size=n)}
    np.savez(path, **arrays)
    return arrays


def minari_episodes(lengths, obs_dim=3, act_dim=2, seed=0, dict_obs=False) -> list:
    """minari EpisodeBuffers (needs minari) with T + 1 observations per T steps."""
    from minari.data_collector import EpisodeBuffer

    rng = np.random.default_rng(seed)
    out = []
    for e, T in enumerate(lengths):
        if dict_obs:
            obs = {"b_vel": rng.standard_normal((T + 1, 2)).astype(np.float32),
                   "a_pos": rng.standard_normal((T + 1, obs_dim)).astype(np.float32)}
        else:
            obs = rng.standard_normal((T + 1, obs_dim)).astype(np.float32)
        trunc = np.zeros(T, bool)
        trunc[-1] = True
        out.append(EpisodeBuffer(id=e, seed=100 + e, observations=obs,
                                 actions=rng.uniform(-1, 1, (T, act_dim)).astype(np.float32),
                                 rewards=rng.standard_normal(T), terminations=np.zeros(T, bool), truncations=trunc))
    return out


def make_minari(dataset_id: str, lengths, obs_dim=3, act_dim=2, seed=0, dict_obs=False) -> list:
    """Create a local Minari dataset (under $MINARI_DATASETS_PATH) through minari's own API."""
    import minari
    from gymnasium import spaces

    buffers = minari_episodes(lengths, obs_dim, act_dim, seed, dict_obs)
    box = spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
    obs_space = spaces.Dict({"a_pos": box, "b_vel": spaces.Box(-np.inf, np.inf, (2,), np.float32)}) if dict_obs else box
    with pytest.warns(UserWarning):  # minari warns about every metadata field left out
        minari.create_dataset_from_buffers(dataset_id, buffers, observation_space=obs_space,
                                           action_space=spaces.Box(-1, 1, (act_dim,), np.float32))
    return buffers
