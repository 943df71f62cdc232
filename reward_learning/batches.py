"""Training pairs as indices into the stored episodes, and the per-member batch order.

A pair is two start steps into the pool's flat (obs, act) store; a batch gathers its segments'
steps on the training device when it is used. Neither the pool's pairs nor their segments are
ever materialised: memory is the pool's episodes plus about 40 bytes a pair, whatever the number
of pairs (the reference code keeps 2 x H x (obs_dim + act_dim) floats per pair).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from prefdata.common.errors import PrefDataError
from prefdata.format import PreferenceDataset


@dataclass
class LabelledPairs:
    """The labels chosen for training, one row per training example.

    start: (N, 2) int64 flat pool step of each segment's first step; label, oracle: (N, 2) float32
    label distributions ([:, 1] = P(second preferred)); group: (N,) int64 id of the (ordered)
    segment pair, so that every label of one pair falls on the same side of the validation split;
    corrupted: (N,) bool, the simulated teacher changed the label, or None where that is unknown
    (imported and human labels).
    """

    start: np.ndarray
    label: np.ndarray
    oracle: np.ndarray
    group: np.ndarray
    corrupted: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.start)

    def subset(self, idx: np.ndarray) -> LabelledPairs:
        return LabelledPairs(self.start[idx], self.label[idx], self.oracle[idx], self.group[idx],
                             None if self.corrupted is None else self.corrupted[idx])


def corrupted_known(attrs: dict) -> bool:
    """Whether the dataset's ``corrupted`` flags say which labels a simulated teacher changed: true for
    ``prefdata generate`` data (every annotator a B-Pref teacher), false for imports and human labels,
    whose flags are at best disagreement with a true return."""
    entries = attrs.get("annotators") or []
    return ("imported_from" not in attrs and isinstance(entries, list) and bool(entries)
            and all(isinstance(a, dict) and "eps_mistake" in (a.get("params") or {}) for a in entries))


def annotator_names(attrs: dict) -> list[str]:
    """Annotator names by id, from the dataset's ``annotators`` attribute."""
    entries = attrs.get("annotators") or []
    if not isinstance(entries, list):
        return []
    return [str(a.get("name", f"annotator{k}")) if isinstance(a, dict) else str(a) for k, a in enumerate(entries)]


def read_pairs(ds: PreferenceDataset, annotators: str = "all") -> LabelledPairs:
    """The dataset's labelled pairs under an annotator selection.

    ``annotators``: 'all' (every label row is an example), an annotator's name or numeric id
    (its rows only), or 'majority' (one example per distinct segment pair: the majority vote of
    its labels' preferred sides, ties and equal votes giving (0.5, 0.5)).
    """
    if len(ds) == 0:
        raise PrefDataError(f"{ds.path}: the dataset has no labelled pairs to train on")
    table = ds.table
    episode, start = ds.segment_index
    seg_start = ds.pool.segment_steps(episode, start, 1)[:, 0]  # (M,) first flat step of each segment
    key = table.seg[:, 0] * np.int64(len(episode)) + table.seg[:, 1]
    if np.all(key[1:] > key[:-1]):
        # Generated files store each pair once in order: np.unique's inverse is then 0..N-1, and
        # skipping its sort saves about 400 MB of temporaries at 10M pairs.
        group = np.arange(len(key), dtype=np.int64)
    else:
        group = np.unique(key, return_inverse=True)[1].astype(np.int64)
    del key
    pairs = LabelledPairs(seg_start[table.seg], table.label, table.oracle_label, group,
                          table.corrupted if corrupted_known(ds.attrs) else None)
    if annotators == "all":
        return _informative(pairs, ds)
    if annotators == "majority":
        return _informative(majority_vote(pairs), ds)
    names = annotator_names(ds.attrs)
    if names.count(annotators) > 1:
        ids = [str(k) for k, name in enumerate(names) if name == annotators]
        raise PrefDataError(f"annotators: {ds.path} has {len(ids)} annotators named {annotators!r} (ids "
                            f"{', '.join(ids)}); choose one by its numeric id")
    if annotators in names:
        who = names.index(annotators)
    elif annotators.isdigit():
        who = int(annotators)
    else:
        raise PrefDataError(f"annotators: {annotators!r} is not 'all', 'majority', or an annotator of "
                            f"this dataset (names: {', '.join(names) or 'none recorded'}; or a numeric id)")
    rows = np.flatnonzero(table.annotator == who)
    if len(rows) == 0:
        raise PrefDataError(f"annotators: annotator {annotators!r} gave no labels in {ds.path}")
    return _informative(pairs.subset(rows), ds)


def _informative(pairs: LabelledPairs, ds: PreferenceDataset) -> LabelledPairs:
    """Refuse labels that are all 'equal' (0.5, 0.5): every reward function fits them equally well."""
    if np.all(pairs.label[:, 1] == 0.5):
        raise PrefDataError(f"{ds.path}: all {len(pairs)} labels chosen are 'equal' (0.5, 0.5), so there is "
                            "nothing to learn a preference from")
    return pairs


def majority_vote(pairs: LabelledPairs) -> LabelledPairs:
    """One example per segment pair: label (0, 1) if more labels prefer the second segment than the
    first, (1, 0) for the reverse, (0.5, 0.5) on a tie. Equal labels vote for neither side."""
    n_groups = int(pairs.group.max()) + 1
    vote = np.sign(pairs.label[:, 1] - pairs.label[:, 0]).astype(np.int64)
    total = np.bincount(pairs.group, weights=vote, minlength=n_groups)
    first = np.full(n_groups, len(pairs), dtype=np.int64)
    np.minimum.at(first, pairs.group, np.arange(len(pairs), dtype=np.int64))
    second = (np.sign(total) + 1) / 2
    label = np.stack([1 - second, second], axis=1).astype(np.float32)
    return LabelledPairs(pairs.start[first], label, pairs.oracle[first], np.arange(n_groups, dtype=np.int64))


def split_validation(pairs: LabelledPairs, fraction: float, max_pairs: int,
                     rng: np.random.Generator) -> tuple[LabelledPairs, LabelledPairs]:
    """Hold out a random ``fraction`` of the segment pairs (at most about ``max_pairs`` rows) for
    validation; every label of a held-out segment pair is held out. Returns (train, val)."""
    groups = np.unique(pairs.group)
    n_val = min(int(round(fraction * len(groups))), int(max_pairs * len(groups) / len(pairs)))
    held = np.zeros(int(pairs.group.max()) + 1, dtype=bool)
    held[rng.choice(groups, size=n_val, replace=False)] = True
    is_val = held[pairs.group]
    train, val = pairs.subset(np.flatnonzero(~is_val)), pairs.subset(np.flatnonzero(is_val))
    if len(train) == 0:
        raise PrefDataError(f"validation fraction {fraction} leaves no pair to train on")
    return train, val


class SegmentGather:
    """Gathers segments from the pool's flat (obs, act) store on the training device.

    features: (S, obs_dim + act_dim) float32, the pool's steps.
    """

    def __init__(self, features: np.ndarray, segment_length: int, device: torch.device):
        self.features = torch.from_numpy(features).to(device)
        self.offsets = torch.arange(segment_length, device=device)

    def __call__(self, start: torch.Tensor) -> torch.Tensor:
        """start: (..., 2) int64 first steps -> (..., 2, H, D) float32."""
        steps = start.unsqueeze(-1) + self.offsets
        return self.features[steps]


class BatchOrder:
    """Each member's own order over the training pairs, one epoch at a time.

    Schedule 'pebble': every epoch a fresh permutation per member, cut into consecutive batches
    (the last one smaller). Schedule 'mcp': each member reads a stream of concatenated permutations
    in full batches, so a fixed number of iterations spans epochs without short batches.
    """

    def __init__(self, n: int, members: int, batch: int, full_batches: bool):
        self.n, self.members, self.batch, self.full_batches = n, members, batch, full_batches
        self.current = np.zeros((members, 0), dtype=np.int64)
        """(members, k) the unread rest of the current permutations (mcp only)."""

    def epoch(self, steps: int, rng: np.random.Generator) -> np.ndarray:
        """The next epoch's pair indices, (members, L): batch k is ``[:, k * batch:(k + 1) * batch]``.
        L = n for 'pebble' (``steps`` must be ceil(n / batch)); L = steps * batch for 'mcp'."""
        if not self.full_batches:
            return self._permutations(rng)
        need = steps * self.batch
        parts, have = [self.current], self.current.shape[1]
        while have < need:
            parts.append(self._permutations(rng))
            have += self.n
        stream = np.concatenate(parts, axis=1)
        self.current = stream[:, need:]
        return stream[:, :need]

    def _permutations(self, rng: np.random.Generator) -> np.ndarray:
        """(members, n): one fresh permutation per member, filled in place (np.stack would hold two copies)."""
        out = np.empty((self.members, self.n), dtype=np.int64)
        for m in range(self.members):
            out[m] = rng.permutation(self.n)
        return out
