"""Minari datasets (>= 0.5), read through the minari package or with a plain h5py reader.

A dataset lives in ``$MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``) under
``<namespace>/<name>-v<N>/data/`` with ``metadata.json`` and ``main_data.hdf5``: groups
``episode_{i}`` holding ``observations`` (T + 1, ...), ``actions`` (T, ...), ``rewards`` (T,),
``terminations`` and ``truncations`` (T,). Dict and tuple spaces are subgroups; they are flattened
to one vector per step, leaves in sorted key order (tuple entries in index order).
A source is a dataset id, the dataset's folder, its ``data/`` folder or its ``main_data.hdf5``.

Import: step t is (observations[t], actions[t], rewards[t]); the final observation is dropped
(our episodes store T observations). Export writes the pool's episodes through minari's own
storage; since our episodes have no final observation, the last one is repeated, terminations are
all False and the last step is marked truncated.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import traceback
from collections.abc import Iterable, Sequence
from pathlib import Path

import h5py
import numpy as np
from tqdm import tqdm

from prefdata.common.errors import NO_ROOM, OutOfSpace, PrefDataError
from prefdata.common.paths import check_regular_file
from prefdata.episodes import Episode, EpisodeSet
from prefdata.format import PreferenceDataset, link_problems
from prefdata.format.read import check_sizes, from_hdf5
from prefdata.importers.d4rl import episodes_only
from prefdata.importers.interface import ImportConfig, Imported, Storage, one_source

MAIN_FILE = "main_data.hdf5"
METADATA_FILE = "metadata.json"
INSTALL_HINT = "pip install 'prefdata[minari]' (minari==0.5.4 and pillow)"


def minari_root() -> Path:
    """Where minari keeps datasets: $MINARI_DATASETS_PATH, else ~/.minari/datasets."""
    env = os.environ.get("MINARI_DATASETS_PATH")
    return Path(env) if env else Path.home() / ".minari" / "datasets"


def locate(source: str) -> Path:
    """The ``data/`` folder (holding metadata.json) of a dataset given by id or path."""
    path = Path(source)
    candidates = [path.parent] if path.name == MAIN_FILE else [path, path / "data"]
    candidates.append(minari_root() / source / "data")
    for c in candidates:
        if c.is_dir() and (c / METADATA_FILE).is_file():
            return c
    raise PrefDataError(f"{source}: no Minari dataset there (looked for {METADATA_FILE} at that path, its data/ "
                        f"folder, and dataset id {source!r} under {minari_root()}; set MINARI_DATASETS_PATH)")


def is_minari(path: Path) -> bool:
    if path.is_file() and path.name == MAIN_FILE:
        return (path.parent / METADATA_FILE).is_file()
    return path.is_dir() and ((path / METADATA_FILE).is_file() or (path / "data" / METADATA_FILE).is_file())


def read_metadata(data_dir: Path) -> dict:
    try:
        return json.loads((data_dir / METADATA_FILE).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise PrefDataError(f"{data_dir / METADATA_FILE}: unreadable Minari metadata ({e})") from None


def _leaf_order(key: str) -> tuple:
    return (0, int(key[7:]), "") if key.startswith("_index_") and key[7:].isdigit() else (1, 0, key)


def flatten_steps(value, name: str) -> tuple[np.ndarray, list[str]]:
    """A space's per-step values (array, dict or tuple of them, or an HDF5 dataset / group) ->
    (T, dim) float32 and the leaf names with their widths."""
    if isinstance(value, (dict, h5py.Group)):
        items = sorted(value.items(), key=lambda kv: _leaf_order(kv[0]))
    elif isinstance(value, (tuple, list)):
        items = [(f"_index_{i}", v) for i, v in enumerate(value)]
    else:
        arr = np.asarray(value[()] if isinstance(value, h5py.Dataset) else value)
        if arr.dtype.kind not in "biuf":
            raise PrefDataError(f"{name}: only numeric spaces can be imported, got dtype {arr.dtype}")
        flat = arr.reshape(len(arr), -1).astype(np.float32)
        return flat, [f"{name}[{flat.shape[1]}]"]
    parts = [flatten_steps(v, f"{name}/{k}") for k, v in items]
    if not parts:
        raise PrefDataError(f"{name}: an empty dict or tuple space")
    return np.concatenate([p[0] for p in parts], axis=1), [n for p in parts for n in p[1]]


def _episode(obs, act, rewards, seed, what: str) -> tuple[Episode, list[str]] | None:
    """One Minari episode in our terms, or None when it has no steps."""
    rewards = np.asarray(rewards, dtype=np.float32).reshape(-1)
    T = len(rewards)
    if T == 0:
        return None
    obs, keys = flatten_steps(obs, "observations")
    act, _ = flatten_steps(act, "actions")
    if len(obs) != T + 1 or len(act) != T:
        raise PrefDataError(f"{what}: {len(obs)} observations and {len(act)} actions for {T} rewards "
                            "(Minari stores T + 1 observations)")
    seed = -1 if seed is None else int(seed)
    return Episode(obs=obs[:T], act=act, reward=rewards, success=None, physics=None,
                   source_policy="minari", source_seed=seed), keys


def read_with_h5py(data_dir: Path, progress: bool = False) -> tuple[list[Episode], list[str]]:
    """Episodes and observation keys with nothing but h5py (the HDF5 backend's layout)."""
    meta = read_metadata(data_dir)
    if meta.get("data_format", "hdf5") != "hdf5":
        raise PrefDataError(f"{data_dir}: data format {meta.get('data_format')!r} needs the minari package "
                            f"(--reader minari; {INSTALL_HINT})")
    main = data_dir / MAIN_FILE
    check_regular_file(main)
    try:
        f = h5py.File(main, "r")
    except OSError as e:
        raise PrefDataError(f"{main}: not a readable HDF5 file: {e}") from None
    episodes, keys = [], []
    with f:
        links = link_problems(f)
        if links:
            raise PrefDataError(f"{main}: {links[0]}")
        names = sorted((k for k in f if k.startswith("episode_") and k[8:].isdigit()), key=lambda k: int(k[8:]))
        for name in tqdm(names, desc="minari episodes", disable=not progress, leave=False):
            g = f[name]
            missing = [k for k in ("observations", "actions", "rewards") if k not in g]
            if missing:
                raise PrefDataError(f"{main}: /{name} lacks {', '.join(missing)}")
            out = _episode(g["observations"], g["actions"], g["rewards"][()], g.attrs.get("seed"), f"{main}:/{name}")
            if out is not None:
                episodes.append(out[0])
                keys = out[1]
    return episodes, keys


def read_with_minari(data_dir: Path, progress: bool = False) -> tuple[list[Episode], list[str]]:
    """Episodes and observation keys through ``minari.MinariDataset`` (any backend minari reads)."""
    minari = require_minari()
    try:
        ds = minari.MinariDataset(data_dir)
        ids = list(ds.episode_indices)
        seeds = [m.get("seed") for m in ds.storage.get_episode_metadata(ids)]
        episodes, keys = [], []
        for ep, seed in tqdm(zip(ds.iterate_episodes(), seeds), total=len(ids), desc="minari episodes",
                             disable=not progress, leave=False):
            out = _episode(ep.observations, ep.actions, ep.rewards, seed, f"{data_dir}: episode {ep.id}")
            if out is not None:
                episodes.append(out[0])
                keys = out[1]
    except Exception as e:  # minari's own checks and errors, and h5py's on a damaged file
        inside_minari = any("/minari/" in f.filename.replace("\\", "/") for f in traceback.extract_tb(e.__traceback__))
        if not isinstance(e, (ValueError, KeyError, OSError, AssertionError)) and not from_hdf5(e) and not inside_minari:
            raise
        raise PrefDataError(f"{data_dir}: minari could not read the dataset ({type(e).__name__}: {e})") from None
    return episodes, keys


def require_minari():
    try:
        import minari
    except ImportError as e:
        raise PrefDataError(f"the minari package is not available ({e}); {INSTALL_HINT}") from None
    return minari


def have_minari() -> bool:
    try:
        require_minari()
    except PrefDataError:
        return False
    return True


def read_minari(source: str, reader: str = "auto", progress: bool = False) -> tuple[EpisodeSet, dict]:
    """All episodes of a Minari dataset and a description (dataset_id, obs_keys, reader, data_dir)."""
    data_dir = locate(source)
    meta = read_metadata(data_dir)
    main = data_dir / MAIN_FILE
    if main.is_file() and h5py.is_hdf5(main):  # before either reader allocates what a damaged shape claims
        from prefdata.format.read import damaged_hdf5

        with damaged_hdf5(main), h5py.File(main, "r") as f:
            check_sizes(f, main)
    use = reader if reader != "auto" else ("minari" if have_minari() else "h5py")
    episodes, keys = (read_with_minari if use == "minari" else read_with_h5py)(data_dir, progress)
    if not episodes:
        raise PrefDataError(f"{data_dir}: the dataset has no episodes with steps")
    dataset_id = str(meta.get("dataset_id") or data_dir.parent.name)
    episodes = [e._replace(source_policy=f"minari:{dataset_id}") for e in episodes]
    try:
        pool = EpisodeSet.from_episodes(episodes)
    except PrefDataError as e:
        raise PrefDataError(f"{data_dir}: {e}") from None
    return pool, {"dataset_id": dataset_id, "obs_keys": keys, "reader": use, "data_dir": str(data_dir)}


class MinariDatasetStorage(Storage):
    """``prefdata import minari ID_OR_PATH``: episodes as the pool (no pairs) plus held-out episodes;
    label them with ``prefdata generate --source minari:ID``. Export writes the pool's episodes."""

    name = "minari"
    summary = "Minari dataset by id or path (minari package or plain h5py reader); export too"

    @classmethod
    def detect(cls, path: Path) -> bool:
        return is_minari(path)

    def read(self, sources: Sequence[str], config: ImportConfig) -> Imported:
        source = one_source(sources, self.name)
        episodes, info = read_minari(source, config.reader, progress=config.progress)
        return episodes_only(episodes, info["dataset_id"], self.name, sources, config, obs_keys=info["obs_keys"],
                             minari_reader=info["reader"], minari_data_dir=info["data_dir"])

    def write(self, ds: PreferenceDataset, out: str, force: bool = False, progress: bool = False) -> str:
        """Write ``ds``'s pool as Minari dataset id ``out`` under ``minari_root()``."""
        minari = require_minari()
        from gymnasium import spaces
        from minari.data_collector import EpisodeBuffer
        from minari.dataset.minari_dataset import parse_dataset_id
        from minari.dataset.minari_storage import MinariStorage

        try:
            parse_dataset_id(out)
        except ValueError as e:
            raise PrefDataError(f"minari: {e}") from None
        target = minari_root() / out
        if target.exists() and not force:
            raise PrefDataError(f"{target} already exists (Minari dataset {out}); pass --force to overwrite it")
        pool = ds.pool
        target.parent.mkdir(parents=True, exist_ok=True)
        needed = pool.obs.nbytes * 2 + pool.act.nbytes + pool.reward.nbytes * 3 + (1 << 20)
        free = shutil.disk_usage(target.parent).free
        if free < needed:  # before minari's HDF5 writer meets a full disk (it crashes there)
            raise OutOfSpace(f"{target.parent}: no room to write the {needed / 2**20:.1f} MB Minari dataset "
                             f"({free / 2**20:.1f} MB free); nothing was written")
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
        try:
            box = lambda dim: spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)  # noqa: E731
            meta = {"dataset_id": out, "minari_version": minari.__version__, "algorithm_name": "prefdata export",
                    "description": f"Segment pool of the prefdata dataset {ds.path.name} (env {ds.attrs.get('env')}); "
                                   "the final observation of each episode repeats the last stored one."}

            def write() -> None:
                storage = MinariStorage.new(tmp / "data", observation_space=box(pool.obs_dim),
                                            action_space=box(pool.act_dim), data_format="hdf5")
                storage.update_metadata(meta)
                storage.update_episodes(tqdm(_buffers(pool, EpisodeBuffer), total=pool.n_episodes,
                                             desc="minari export", disable=not progress, leave=False))

            _in_child(write, target)
            _replace_dir(tmp, target)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return out


def _in_child(write, target: Path) -> None:
    """Run minari's writer in a forked child: when the disk fills under it, HDF5's failure paths end
    in tracebacks and a segmentation fault, which then end only the child; the caller removes its
    temporary folder and reports one line (the child's stderr, HDF5's messages, is kept out of it and
    its last line named when the failure is not a full disk)."""
    err = tempfile.TemporaryFile()
    pid = os.fork()
    if pid == 0:  # the child: write, and say how it ended by the exit code alone
        os.dup2(err.fileno(), 2)
        code = 0
        try:
            write()
        except OSError as e:
            code = 28 if e.errno in NO_ROOM else 1
        except BaseException:
            code = 1
        os._exit(code)
    _, status = os.waitpid(pid, 0)
    err.seek(0)
    lines = [line for line in err.read().decode(errors="replace").splitlines() if line.strip()]
    err.close()
    if status == 0:
        return
    free = shutil.disk_usage(target.parent).free
    if os.WIFEXITED(status) and os.WEXITSTATUS(status) == 28 or free < (1 << 20):
        raise OutOfSpace(f"{target.parent}: no room to write the Minari dataset ({free / 2**20:.1f} MB free); "
                         "nothing was written")
    how = f"signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status) else f"exit {os.WEXITSTATUS(status)}"
    last = f": {lines[-1][:200]}" if lines else ""
    raise PrefDataError(f"minari: writing the dataset {target.name} failed ({how}{last}); nothing was written")


def _buffers(pool: EpisodeSet, buffer_type) -> Iterable:
    for e, ep in enumerate(pool):
        T = len(ep.reward)
        truncations = np.zeros(T, bool)
        truncations[-1] = True
        yield buffer_type(id=e, seed=ep.source_seed if ep.source_seed >= 0 else None,
                          observations=np.concatenate([ep.obs, ep.obs[-1:]]), actions=ep.act,
                          rewards=ep.reward, terminations=np.zeros(T, bool), truncations=truncations)


def _replace_dir(new: Path, target: Path) -> None:
    """Move ``new`` onto ``target``; an old ``target`` is removed only after the move succeeded."""
    old = None
    if target.exists():
        old = target.with_name(f".{target.name}.old")
        shutil.rmtree(old, ignore_errors=True)
        os.replace(target, old)
    os.replace(new, target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
