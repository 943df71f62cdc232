"""The B-Pref simulated teachers, vectorised over pairs.

Order of operations (B-Pref ``get_label``; see docs/format.md and docs/teachers.md):
1. skip: with thres_skip > 0 a pair is dropped unless max(R0, R1) > thres_skip (undiscounted sums);
2. equal mask: |R0 - R1| < thres_equal on undiscounted sums of the kept pairs;
3. myopia: discounted sums with weight gamma**(H-1-t) on step t, so the LAST step weighs 1;
4. rational label: second segment preferred when D0 < D1 (exact ties give the first);
5. stochastic (finite beta): label ~ Bernoulli(sigmoid(beta * (D1 - D0)));
6. mistake: each label flipped independently with probability eps_mistake;
7. equal overrides everything: y = (0.5, 0.5).

Thresholds are adaptive (paper Eq. 4): margin = mean_return * H / T, thres = eps * margin, with eps
applied once (B-Pref squares it after its first session; the paper and MCP's code do not).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Sequence

import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.common.spec import parse_spec

RATIONAL = math.inf


@dataclass(frozen=True)
class TeacherParams:
    """One simulated teacher. ``beta`` is the rationality (inf, or <= 0 as in B-Pref, means perfectly
    rational); ``gamma`` the myopia discount in (0, 1]; ``eps_mistake`` the flip probability;
    ``eps_skip`` and ``eps_equal`` multiples of the adaptive margin."""

    beta: float = RATIONAL
    gamma: float = 1.0
    eps_mistake: float = 0.0
    eps_skip: float = 0.0
    eps_equal: float = 0.0
    name: str = "custom"

    def __post_init__(self) -> None:
        for key in ("eps_mistake", "eps_skip", "eps_equal"):
            value = getattr(self, key)
            if not (0.0 <= value <= 1.0):
                raise PrefDataError(f"teacher: {key} must lie in [0, 1], got {value}")
        if not (0.0 < self.gamma <= 1.0):
            raise PrefDataError(f"teacher: gamma must lie in (0, 1], got {self.gamma}")
        if math.isnan(self.beta) or self.beta < 0:
            raise PrefDataError(f"teacher: beta must be > 0, or inf (or 0) for rational, got {self.beta}")

    @property
    def rational(self) -> bool:
        return self.beta <= 0 or math.isinf(self.beta)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["beta"] = "inf" if self.rational else float(self.beta)
        return d


PRESETS: dict[str, TeacherParams] = {
    "oracle": TeacherParams(name="oracle"),
    "mistake": TeacherParams(eps_mistake=0.1, name="mistake"),
    "stochastic": TeacherParams(beta=1.0, name="stochastic"),
    "skip": TeacherParams(eps_skip=0.1, name="skip"),
    "myopic": TeacherParams(gamma=0.9, name="myopic"),
    "equal": TeacherParams(eps_equal=0.1, name="equal"),
}
_ALIASES = {"noisy": "stochastic"}
_FIELDS = ("beta", "gamma", "eps_mistake", "eps_skip", "eps_equal")


def parse_teacher(spec: str) -> TeacherParams:
    """Parse ``"mistake"``, ``"beta=1,gamma=0.9,eps_mistake=0.2"`` or ``"mistake,eps_mistake=0.2"``
    (a preset with overrides). Unknown names and keys raise PrefDataError."""
    parsed = parse_spec(spec, "teacher", f"a preset name ({', '.join(PRESETS)}) or key=value pairs",
                        name_word="preset")
    base: dict = asdict(PRESETS["oracle"])
    if parsed.name is not None:
        key = _ALIASES.get(parsed.name, parsed.name)
        if key not in PRESETS:
            raise PrefDataError(
                f"teacher: unknown teacher {parsed.name!r}; presets are {', '.join(PRESETS)}, "
                f"or give key=value pairs from {', '.join(_FIELDS)}")
        base = asdict(PRESETS[key])
    for key, value in parsed.options.items():
        if key not in _FIELDS:
            raise PrefDataError(f"teacher: unknown parameter {key!r} in {spec!r}; known: {', '.join(_FIELDS)}")
        try:
            base[key] = RATIONAL if value.lower() in ("inf", "rational") else float(value)
        except ValueError:
            raise PrefDataError(f"teacher: {key} must be a number, got {value!r}") from None
    if parsed.options:
        base["name"] = spec.replace(" ", "")
    return TeacherParams(**base)


@dataclass(frozen=True)
class Thresholds:
    """The adaptive thresholds actually used, and where they came from."""

    mean_return: float
    segment_length: int
    episode_length: int
    margin: float
    thres_skip: float
    thres_equal: float
    mean_return_source: str = "mean true return of the pool's episodes"

    def to_dict(self) -> dict:
        return asdict(self)


def adaptive_thresholds(params: TeacherParams, mean_return: float, segment_length: int,
                        episode_length: int, source: str = "mean true return of the pool's episodes") -> Thresholds:
    """Paper Eq. 4 with eps applied once: margin = mean_return * H / T; thres = eps * margin."""
    if episode_length < 1 or segment_length < 1:
        raise PrefDataError("teacher: segment and episode lengths must be >= 1")
    margin = float(mean_return) * segment_length / episode_length
    return Thresholds(mean_return=float(mean_return), segment_length=int(segment_length),
                      episode_length=int(episode_length), margin=margin,
                      thres_skip=params.eps_skip * margin, thres_equal=params.eps_equal * margin,
                      mean_return_source=source)


@dataclass
class Labels:
    """Teacher output over the KEPT pairs (skipped ones removed).

    kept: (N,) bool over the input pairs; label, oracle_label: (K, 2) float32 distributions where
    column 1 is P(second segment preferred); corrupted: (K,) bool, the label was changed by a
    mistake flip or a stochastic draw (equal-labelled pairs are never corrupted); equal: (K,) bool.
    """

    kept: np.ndarray
    label: np.ndarray
    oracle_label: np.ndarray
    corrupted: np.ndarray
    equal: np.ndarray

    @property
    def n_skipped(self) -> int:
        return int((~self.kept).sum())


def one_hot(second: np.ndarray) -> np.ndarray:
    """(N,) bool 'second preferred' -> (N, 2) float32 distribution."""
    second = np.asarray(second, dtype=bool)
    return np.stack([~second, second], axis=1).astype(np.float32)


def oracle_labels(r0: np.ndarray, r1: np.ndarray) -> np.ndarray:
    """The perfectly rational teacher on undiscounted sums. r0, r1: (N, H) -> (N, 2) float32."""
    return one_hot(_sums(r0) < _sums(r1))


def _sums(r: np.ndarray) -> np.ndarray:
    return np.asarray(r, dtype=np.float64).sum(axis=1)


def label_pairs(r0: np.ndarray, r1: np.ndarray, params: TeacherParams, thresholds: Thresholds,
                rng: np.random.Generator) -> Labels:
    """Label pairs with one teacher. r0, r1: (N, H) true per-step rewards of the first and second
    segments. Random draws come only from ``rng``: stochastic draws first, then mistake draws."""
    r0 = np.asarray(r0, dtype=np.float64)
    r1 = np.asarray(r1, dtype=np.float64)
    if r0.shape != r1.shape or r0.ndim != 2:
        raise PrefDataError(f"teacher: reward arrays must both be (N, H), got {r0.shape} and {r1.shape}")
    if not (np.all(np.isfinite(r0)) and np.all(np.isfinite(r1))):
        raise PrefDataError("teacher: rewards contain NaN or infinite values")
    R0, R1 = r0.sum(axis=1), r1.sum(axis=1)
    kept = np.ones(len(R0), dtype=bool)
    if thresholds.thres_skip > 0:
        kept = np.maximum(R0, R1) > thresholds.thres_skip
    r0, r1, R0, R1 = r0[kept], r1[kept], R0[kept], R1[kept]
    equal = np.abs(R0 - R1) < thresholds.thres_equal
    H = r0.shape[1]
    weights = params.gamma ** np.arange(H - 1, -1, -1, dtype=np.float64)
    D0, D1 = r0 @ weights, r1 @ weights
    rational_second = D0 < D1
    second = rational_second
    if not params.rational:
        p_second = 1.0 / (1.0 + np.exp(-params.beta * (D1 - D0)))
        second = rng.random(len(D0)) < p_second
    if params.eps_mistake > 0:
        second = second ^ (rng.random(len(D0)) < params.eps_mistake)
    label = one_hot(second)
    label[equal] = 0.5
    return Labels(kept=kept, label=label, oracle_label=one_hot(R0 < R1),
                  corrupted=(~equal) & (second != rational_second), equal=equal)


@dataclass(frozen=True)
class Annotator:
    """A named teacher in a crowd; its id is its position in the crowd."""

    name: str
    params: TeacherParams


@dataclass
class CrowdLabels:
    """Labels from a crowd, one row per (pair, annotator) label.

    pair: (M,) int64 index into the input pairs; annotator: (M,) int32; label, oracle_label: (M, 2);
    corrupted: (M,) bool; n_skipped: queries an annotator was asked and skipped.
    """

    pair: np.ndarray
    annotator: np.ndarray
    label: np.ndarray
    oracle_label: np.ndarray
    corrupted: np.ndarray
    n_skipped: int
    thresholds: list[Thresholds] = field(default_factory=list)


def label_crowd(r0: np.ndarray, r1: np.ndarray, annotators: Sequence[Annotator], mean_return: float,
                episode_length: int, rng: np.random.Generator, mode: str = "split") -> CrowdLabels:
    """Label pairs with several annotators.

    mode ``split``: each pair goes to one annotator drawn uniformly (different pairs);
    mode ``all``: every annotator labels every pair (the paper's conflicting opinions).
    A single annotator in either mode is the ordinary one-teacher case.
    """
    if not annotators:
        raise PrefDataError("teacher: a crowd needs at least one annotator")
    if mode not in ("split", "all"):
        raise PrefDataError(f"teacher: crowd mode must be 'split' or 'all', got {mode!r}")
    n, H = np.asarray(r0).shape
    if len(annotators) == 1 or mode == "all":
        assignment = [np.arange(n)] * len(annotators)
    else:
        who = rng.integers(len(annotators), size=n)
        assignment = [np.flatnonzero(who == k) for k in range(len(annotators))]
    pieces = []
    skipped = 0
    thresholds = []
    for k, (annotator, idx) in enumerate(zip(annotators, assignment)):
        th = adaptive_thresholds(annotator.params, mean_return, H, episode_length)
        thresholds.append(th)
        out = label_pairs(r0[idx], r1[idx], annotator.params, th, rng)
        skipped += out.n_skipped
        kept_idx = idx[out.kept]
        pieces.append((kept_idx, np.full(len(kept_idx), k, np.int32), out))
    pair = np.concatenate([p[0] for p in pieces]).astype(np.int64)
    order = np.lexsort((np.concatenate([p[1] for p in pieces]), pair))
    return CrowdLabels(
        pair=pair[order],
        annotator=np.concatenate([p[1] for p in pieces])[order],
        label=np.concatenate([p[2].label for p in pieces])[order],
        oracle_label=np.concatenate([p[2].oracle_label for p in pieces])[order],
        corrupted=np.concatenate([p[2].corrupted for p in pieces])[order],
        n_skipped=skipped, thresholds=thresholds)
