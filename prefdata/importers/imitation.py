"""A pickled ``imitation`` PreferenceDataset (``PreferenceDataset.save``), read without imitation.

The pickle holds ``fragments1``, ``fragments2`` (lists of ``TrajectoryWithRew``: ``obs`` (T + 1, ...),
``acts`` (T, ...), ``rews`` (T,), ``infos``, ``terminal``) and ``preferences`` (N,) float64, the
probability that the FIRST fragment is preferred: the opposite of our direction, so
y[:, 1] = 1 - preferences. A fragment's step t is (obs[t], acts[t], rews[t]); the final
observation obs[T] is dropped. ``rews`` are the environment's rewards (imitation records them
beneath its learned-reward wrapper), so oracle labels and the corrupted flag are computed from
them. Every fragment becomes its own pool episode; there are no held-out episodes.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.format import PairTable
from prefdata.importers.interface import (
    ImportConfig,
    Imported,
    Storage,
    human_annotator,
    imported_attrs,
    labels_from_p_second,
    one_source,
    oracle_and_corrupted,
    segments_as_episodes,
)
from prefdata.importers.safe_pickle import PickledPreferenceDataset, safe_load


def _fragment_arrays(fragment, what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """obs (T, d), acts (T, a), rews (T,) or None of one fragment."""
    obs = getattr(fragment, "obs", None)
    acts = getattr(fragment, "acts", None)
    if not isinstance(obs, np.ndarray) or not isinstance(acts, np.ndarray):
        raise PrefDataError(f"{what}: fragments must hold numpy obs and acts (dict observations are not supported)")
    T = len(acts)
    if len(obs) != T + 1:
        raise PrefDataError(f"{what}: a fragment has {len(obs)} observations for {T} actions (expected T + 1)")
    rews = getattr(fragment, "rews", None)
    if rews is not None:
        rews = np.asarray(rews, dtype=np.float32).reshape(-1)
        if len(rews) != T:
            raise PrefDataError(f"{what}: a fragment has {len(rews)} rewards for {T} actions")
    return obs[:T].reshape(T, -1), acts.reshape(T, -1), rews


class ImitationStorage(Storage):
    name = "imitation"
    summary = "pickled imitation PreferenceDataset (P(first) labels, flipped on import)"

    @classmethod
    def detect(cls, path: Path) -> bool:
        if not path.is_file() or path.suffix in (".npz", ".h5", ".hdf5"):
            return False
        with open(path, "rb") as f:
            head = f.read(4096)
        # A pickle (protocol 2+) whose first global is imitation's class.
        return head[:1] == b"\x80" and b"PreferenceDataset" in head

    def read(self, sources: Sequence[str], config: ImportConfig) -> Imported:
        path = Path(one_source(sources, self.name))
        obj = safe_load(path)
        if not isinstance(obj, PickledPreferenceDataset):
            raise PrefDataError(f"{path}: not a pickled imitation PreferenceDataset (found {type(obj).__name__})")
        f1, f2 = getattr(obj, "fragments1", None), getattr(obj, "fragments2", None)
        prefs = getattr(obj, "preferences", None)
        if not isinstance(f1, list) or not isinstance(f2, list) or prefs is None:
            raise PrefDataError(f"{path}: the PreferenceDataset lacks fragments1, fragments2 or preferences")
        prefs = np.asarray(prefs, dtype=np.float64).reshape(-1)
        if not (len(f1) == len(f2) == len(prefs)) or len(prefs) == 0:
            raise PrefDataError(f"{path}: {len(f1)} first and {len(f2)} second fragments for {len(prefs)} preferences")
        parts = [_fragment_arrays(fr, str(path)) for pair in zip(f1, f2) for fr in pair]
        lengths = {len(a) for _, a, _ in parts}
        if len(lengths) != 1:
            raise PrefDataError(f"{path}: fragments have different lengths {sorted(lengths)}; "
                                "our format needs one segment length")
        rewards = [r for _, _, r in parts if r is not None]
        has_reward = len(rewards) == len(parts)
        n, L = len(prefs), lengths.pop()
        obs = np.stack([o for o, _, _ in parts]).reshape(n, 2, L, -1)
        act = np.stack([a for _, a, _ in parts]).reshape(n, 2, L, -1)
        reward = np.stack(rewards).reshape(n, 2, L) if has_reward else np.zeros((n, 2, L), np.float32)
        label = labels_from_p_second(1.0 - prefs, str(path))
        if has_reward:
            oracle, corrupted = oracle_and_corrupted(label, reward[:, 0], reward[:, 1])
        else:
            oracle, corrupted = label, np.zeros(n, bool)
        annotators = [human_annotator(0, f"imitation:{path.stem}", "given", str(path))]
        pool = segments_as_episodes(obs, act, reward, [f"imitation:{path.name}"] * n)
        pairs = PairTable(seg=np.arange(2 * n).reshape(n, 2), label=label, oracle_label=oracle,
                          corrupted=corrupted, annotator=np.zeros(n, np.int32))
        attrs = imported_attrs(self.name, path.stem, L, L, annotators, sources, config, has_true_reward=has_reward,
                               n_queries=n, label_mapping="preferences = P(first preferred); y = (p, 1 - p)")
        return Imported(pool=pool, heldout=None, seg_episode=np.arange(2 * n), seg_start=np.zeros(2 * n, np.int64),
                        pairs=pairs, attrs=attrs)
