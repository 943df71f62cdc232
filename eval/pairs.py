"""The pairs a reward is judged on: fresh segment pairs cut from the held-out episodes.

No pair of the dataset touches its held-out episodes, so a reward model trained on the dataset has
never seen these segments. Segments are drawn as the generator draws them (B-Pref's uniform
scheme). Two label sets come with them: the oracle's (the rational teacher on true returns) and the
dataset's own teacher's, re-applied with the parameters and adaptive thresholds stored in the file,
so that "accuracy against the labels" measures agreement with the kind of (possibly corrupted)
labels the model was trained on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.episodes import EpisodeSet
from prefdata.features import visible_feature
from prefdata.format import PreferenceDataset
from prefdata.queries import sample_segments
from prefdata.teachers import Annotator, TeacherParams, label_crowd, needs_feature, oracle_labels


@dataclass(frozen=True)
class EvalPairs:
    """Segment pairs for evaluation.

    steps: (N, 2, H) int64 flat step indices into the held-out EpisodeSet;
    oracle_label: (N, 2) float32, rational labels on true segment returns;
    label: (N, 2) float32 teacher labels, or None when the dataset names no simulated teacher;
    label_kept: (N,) bool, pairs the teacher did not skip (``label`` rows follow the kept pairs);
    n_ties: pairs whose two true returns are exactly equal (no oracle preference; left out).
    """

    steps: np.ndarray
    oracle_label: np.ndarray
    label: np.ndarray | None
    label_kept: np.ndarray
    n_ties: int

    def __len__(self) -> int:
        return len(self.steps)


def dataset_annotators(ds: PreferenceDataset) -> list[Annotator] | None:
    """The simulated teacher(s) recorded in a dataset's attributes, or None (imported human labels)."""
    records = ds.attrs.get("annotators")
    if not isinstance(records, list) or not records:
        return None
    out = []
    for rec in records:
        params = dict(rec.get("params") or {})
        if not params:
            return None
        beta = params.get("beta", "inf")
        params["beta"] = math.inf if beta in ("inf", None) else float(beta)
        try:
            out.append(Annotator(name=str(rec.get("name", "teacher")), params=TeacherParams(**params)))
        except TypeError as e:
            raise PrefDataError(f"{ds.path}: unreadable teacher parameters in the annotators attribute ({e})") from None
    return out


def heldout_pairs(ds: PreferenceDataset, n_pairs: int, seed: int) -> EvalPairs:
    """``n_pairs`` fresh pairs from the held-out episodes of ``ds``, labelled by the oracle and by
    the dataset's teacher. Draws come from two generators seeded by ``seed`` (segments, teacher)."""
    if n_pairs < 1:
        raise PrefDataError(f"evaluation pairs: need n_pairs >= 1, got {n_pairs}")
    heldout = require_heldout(ds)
    H = ds.segment_length
    seg_rng, teacher_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    episode, start = sample_segments(heldout, 2 * n_pairs, H, seg_rng)
    steps = heldout.segment_steps(episode, start, H).reshape(n_pairs, 2, H)
    r = heldout.reward[steps].astype(np.float64)
    R = r.sum(axis=2)
    ties = R[:, 0] == R[:, 1]
    oracle = oracle_labels(r[:, 0], r[:, 1])
    oracle[ties] = 0.5
    label, kept = _teacher_labels(ds, r, teacher_rng, heldout.obs[steps])
    return EvalPairs(steps=steps, oracle_label=oracle, label=label, label_kept=kept, n_ties=int(ties.sum()))


def _teacher_labels(ds: PreferenceDataset, r: np.ndarray, rng: np.random.Generator,
                    obs: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """Labels of the dataset's teacher on pairs with rewards r: (N, 2, H) and observations
    obs: (N, 2, H, obs_dim). With a crowd in 'all' mode every annotator labels every pair and the
    labels are averaged per pair."""
    n = len(r)
    annotators = dataset_annotators(ds)
    if annotators is None:
        return None, np.zeros(n, dtype=bool)
    mean_return = ds.attrs.get("mean_return")
    episode_length = ds.attrs.get("episode_length")
    if mean_return is None or episode_length is None:
        raise PrefDataError(f"{ds.path}: the teacher's thresholds need the mean_return and episode_length attributes")
    features = None
    if any(needs_feature(a.params) for a in annotators):
        f = visible_feature(ds.attrs["obs_keys"], obs.reshape(-1, obs.shape[-1])).reshape(r.shape)
        features = (f[:, 0], f[:, 1])
    crowd = label_crowd(r[:, 0], r[:, 1], annotators, float(mean_return), int(episode_length), rng,
                        str(ds.attrs.get("crowd_mode", "split")), features)
    kept = np.zeros(n, dtype=bool)
    kept[crowd.pair] = True
    total = np.zeros((n, 2))
    np.add.at(total, crowd.pair, crowd.label)
    per_pair = np.bincount(crowd.pair, minlength=n)
    label = (total[kept] / per_pair[kept, None]).astype(np.float32)
    return label, kept


def require_heldout(ds: PreferenceDataset) -> EpisodeSet:
    if not ds.has_heldout or int(ds.attrs.get("n_heldout_episodes", 1)) == 0:
        raise PrefDataError(f"{ds.path}: the dataset has no held-out episodes, which evaluation needs "
                            "(generate it with --heldout N, e.g. 100)")
    heldout = ds.heldout
    if not np.any(heldout.lengths >= ds.segment_length):
        raise PrefDataError(f"{ds.path}: no held-out episode is at least {ds.segment_length} steps long")
    return heldout
