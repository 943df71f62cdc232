"""The B-Pref simulated teachers, vectorised over pairs.

Order of operations (B-Pref ``get_label``; see docs/format.md and docs/teachers.md):
1. skip: with thres_skip > 0 a pair is dropped unless max(R0, R1) > thres_skip (undiscounted sums);
2. equal mask: |R0 - R1| < thres_equal on undiscounted sums of the kept pairs;
3. myopia: discounted sums with weight gamma**(H-1-t) on step t, so the LAST step weighs 1;
4. rational label: second segment preferred when D0 < D1 (exact ties give the first);
5. stochastic (finite beta): label ~ Bernoulli(sigmoid(beta * (D1 - D0)));
6. mistake: each label flipped independently with probability eps_mistake;
7. pair-dependent noise beyond B-Pref (``noise``: gap, biased, adversarial; rate eps_noise);
8. equal overrides everything: y = (0.5, 0.5).

The pair-dependent teachers (docs/teachers.md) corrupt the rational label where real annotators do:
- ``gap``: flip probability p(d) = 0.5 * exp(-d / s) of the pair's true return gap d = |R0 - R1|, so a
  pair of equal return is a coin toss and clear pairs are rarely flipped; the scale s is solved per
  labelled set (bisection) so that the mean of p over its pairs equals eps_noise (eps_noise < 0.5);
- ``biased``: with probability eps_noise a pair is judged by a visible feature of the segments
  (``prefdata.features``) instead of the task reward;
- ``adversarial``: the round(eps_noise * n) pairs with the largest true gaps are flipped (no draw).

Thresholds are adaptive (paper Eq. 4): margin = mean_return * H / T, thres = eps * margin, with eps
applied once (B-Pref squares it after its first session; the paper and MCP's code do not).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.common.plugins import Registry
from prefdata.common.spec import parse_spec
from prefdata.common.spec import value as spec_value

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
    noise: str = "none"
    """Pair-dependent corruption after the B-Pref steps: 'none' or a corruption's name (``CORRUPTIONS``:
    'gap', 'biased', 'adversarial', and any installed plug-in)."""
    eps_noise: float = 0.0
    """The rate of ``noise``: mean flip probability (gap), share judged by the feature (biased),
    share flipped (adversarial)."""

    def __post_init__(self) -> None:
        for key in ("eps_mistake", "eps_skip", "eps_equal", "eps_noise"):
            value = getattr(self, key)
            if not (0.0 <= value <= 1.0):
                raise PrefDataError(f"teacher: {key} must lie in [0, 1], got {value}")
        if not (0.0 < self.gamma <= 1.0):
            raise PrefDataError(f"teacher: gamma must lie in (0, 1], got {self.gamma}")
        if math.isnan(self.beta) or self.beta < 0:
            raise PrefDataError(f"teacher: beta must be > 0, or inf (or 0) for rational, got {self.beta}")
        if self.noise != "none":
            corruption = CORRUPTIONS.get_or_explain(self.noise) if isinstance(self.noise, str) else None
            if corruption is None:
                raise PrefDataError(f"teacher: noise must be a corruption's name, got {self.noise!r}")
            if corruption.rate_below is not None and self.eps_noise >= corruption.rate_below:
                raise PrefDataError(f"teacher: {self.noise}'s eps_noise must be below {corruption.rate_below:g} "
                                    f"({corruption.rate_note}), got {self.eps_noise}")

    @property
    def rational(self) -> bool:
        return self.beta <= 0 or math.isinf(self.beta)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["beta"] = "inf" if self.rational else float(self.beta)
        if self.noise == "none":
            # B-Pref teachers keep the attributes they always had, so their files stay byte-identical.
            del d["noise"], d["eps_noise"]
        return d


@dataclass(frozen=True)
class CorruptionInput:
    """What a corruption sees of the n pairs it may corrupt (the labelled, non-equal pairs after the
    B-Pref steps): the current labels and the true returns of both segments, and the visible
    feature's sums where the corruption ``needs_feature``."""

    second: np.ndarray
    """(n,) bool: the second segment is labelled better."""
    R0: np.ndarray
    """(n,) float64 true returns of the first segments."""
    R1: np.ndarray
    """(n,) float64 true returns of the second segments."""
    features: tuple[np.ndarray, np.ndarray] | None
    """The visible feature summed over each segment ((n,), (n,)), or None."""


@dataclass(frozen=True)
class Corruption:
    """A pair-dependent teacher corruption, a plug-in of the group ``prefdata.corruptions``
    (``prefdata.common.plugins``): ``apply(pairs, rate, rng) -> (n,) bool`` the new labels of
    ``pairs`` (a ``CorruptionInput``), drawing only from ``rng``. ``--teacher NAME[,eps=E]`` is the
    oracle with it at rate E (default ``default_rate``) after the B-Pref steps; it composes with
    them (``mistake,...`` keys) as the built-ins do."""

    name: str
    apply: Callable[[CorruptionInput, float, np.random.Generator], np.ndarray]
    summary: str
    """One line for docs and listings."""
    default_rate: float = 0.1
    needs_feature: bool = False
    """It reads ``features`` (the visible feature of prefdata.features)."""
    rate_below: float | None = None
    """The rate must stay below this (gap: 0.5, a coin toss)."""
    rate_note: str = ""


def _gap(pairs: CorruptionInput, rate: float, rng: np.random.Generator) -> np.ndarray:
    gap = np.abs(pairs.R0 - pairs.R1)
    second = pairs.second.copy()
    second[draws_below(rng, gap_flip_prob(gap, rate), len(gap))] ^= True
    return second


def _adversarial(pairs: CorruptionInput, rate: float, rng: np.random.Generator) -> np.ndarray:
    gap = np.abs(pairs.R0 - pairs.R1)
    second = pairs.second.copy()
    order = np.argsort(-gap, kind="stable")  # largest gaps first; ties keep pair order
    second[order[:int(round(rate * len(gap)))]] ^= True
    return second


def _biased(pairs: CorruptionInput, rate: float, rng: np.random.Generator) -> np.ndarray:
    assert pairs.features is not None  # needs_feature: label_sums refuses before
    judged = draws_below(rng, rate, len(pairs.second))
    second = pairs.second.copy()
    F0, F1 = pairs.features
    second[judged] = (F0 < F1)[judged]
    return second


GAP = Corruption("gap", _gap, "flips with probability 0.5 exp(-gap / s), s set so the mean flip rate is eps",
                 rate_below=0.5, rate_note="a coin toss")
ADVERSARIAL = Corruption("adversarial", _adversarial, "flips the eps share of pairs with the largest return gaps")
BIASED = Corruption("biased", _biased, "judges an eps share of pairs by a visible feature instead of the reward",
                    needs_feature=True)


def _check_corruption(name: str, obj: object) -> None:
    if not isinstance(obj, Corruption):
        raise PrefDataError(f"teacher corruption {name!r} is {obj!r}, not a prefdata.teachers.Corruption")
    if obj.name != name:
        raise PrefDataError(f"teacher corruption {name!r} is named {obj.name!r}; the entry point's name and the "
                            "corruption's must agree")


CORRUPTIONS: Registry[Corruption] = Registry("prefdata.corruptions", "gap", _check_corruption)
"""Every installed corruption by name (the built-ins gap, biased, adversarial first)."""


def needs_feature(params: TeacherParams) -> bool:
    """Whether the teacher's corruption reads the visible feature of the segments."""
    return params.noise != "none" and CORRUPTIONS[params.noise].needs_feature


PRESETS: dict[str, TeacherParams] = {
    "oracle": TeacherParams(name="oracle"),
    "mistake": TeacherParams(eps_mistake=0.1, name="mistake"),
    "stochastic": TeacherParams(beta=1.0, name="stochastic"),
    "skip": TeacherParams(eps_skip=0.1, name="skip"),
    "myopic": TeacherParams(gamma=0.9, name="myopic"),
    "equal": TeacherParams(eps_equal=0.1, name="equal"),
    "gap": TeacherParams(noise="gap", eps_noise=0.1, name="gap"),
    "biased": TeacherParams(noise="biased", eps_noise=0.1, name="biased"),
    "adversarial": TeacherParams(noise="adversarial", eps_noise=0.1, name="adversarial"),
}
_ALIASES = {"noisy": "stochastic"}
_FIELDS = ("beta", "gamma", "eps_mistake", "eps_skip", "eps_equal", "eps_noise", "eps")
_RATE_OF = {"mistake": "eps_mistake", "skip": "eps_skip", "equal": "eps_equal", "gap": "eps_noise",
            "biased": "eps_noise", "adversarial": "eps_noise"}
"""``eps=E`` sets the rate of the preset it follows (``gap,eps=0.2`` is ``gap,eps_noise=0.2``)."""


def parse_teacher(spec: str) -> TeacherParams:
    """Parse ``"mistake"``, ``"beta=1,gamma=0.9,eps_mistake=0.2"`` or ``"mistake,eps_mistake=0.2"``
    (a preset with overrides; ``eps=E`` is the preset's own rate). Unknown names and keys raise
    PrefDataError."""
    parsed = parse_spec(spec, "teacher", f"a preset name ({', '.join(PRESETS)}) or key=value pairs",
                        name_word="preset")
    base: dict = asdict(PRESETS["oracle"])
    name = None
    rate_of = dict(_RATE_OF)
    if parsed.name is not None:
        name = _ALIASES.get(parsed.name, parsed.name)
        if name not in PRESETS and name in CORRUPTIONS:  # a plug-in corruption is a preset of its own
            base = asdict(TeacherParams(noise=name, eps_noise=CORRUPTIONS[name].default_rate, name=name))
            rate_of[name] = "eps_noise"
        elif name not in PRESETS:
            raise PrefDataError(
                f"teacher: unknown teacher {parsed.name!r}; presets are {', '.join(PRESETS)} (corruptions: "
                f"{', '.join(CORRUPTIONS.names())}), or give key=value pairs from {', '.join(_FIELDS)}")
        else:
            base = asdict(PRESETS[name])
    if "eps" in parsed.options and name in rate_of and rate_of[name] in parsed.options:
        raise PrefDataError(f"teacher: eps and {rate_of[name]} both set {name}'s rate in {spec!r}; give one of them")
    for key, value in parsed.options.items():
        if key not in _FIELDS:
            raise PrefDataError(f"teacher: unknown parameter {key!r} in {spec!r}; known: {', '.join(_FIELDS)}")
        number = spec_value("teacher", key, value, words={"inf": RATIONAL, "rational": RATIONAL})
        if key == "eps":
            if name not in rate_of:
                raise PrefDataError(f"teacher: eps= needs a preset with a rate ({', '.join(rate_of)}), in {spec!r}")
            key = rate_of[name]
        base[key] = number
    if "eps_noise" in parsed.options and base["noise"] == "none":
        raise PrefDataError(f"teacher: eps_noise is the rate of the gap, biased or adversarial noise, and {spec!r} "
                            "has none; start from one of those presets (e.g. gap,eps_noise=0.2)")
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


@dataclass
class PairSums:
    """What a teacher reads of N pairs, (N,) float64 each: ``R0``, ``R1`` the segments' undiscounted
    true returns; ``D[gamma]`` = (D0, D1) their returns discounted by gamma**(H-1-t); ``F`` = (F0, F1)
    the sums of the visible feature (None where no biased teacher needs it). ``H``: segment length.

    Sums rather than (N, H) rewards let a caller fill them chunk by chunk, so labelling 10M pairs never
    holds their per-step rewards at once."""

    H: int
    R0: np.ndarray
    R1: np.ndarray
    D: dict[float, tuple[np.ndarray, np.ndarray]]
    F: tuple[np.ndarray, np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self.R0)

    def subset(self, idx: np.ndarray) -> PairSums:
        return PairSums(self.H, self.R0[idx], self.R1[idx], {g: (d0[idx], d1[idx]) for g, (d0, d1) in self.D.items()},
                        None if self.F is None else (self.F[0][idx], self.F[1][idx]))


def pair_sums(r0: np.ndarray, r1: np.ndarray, gammas: Sequence[float],
              features: tuple[np.ndarray, np.ndarray] | None = None) -> PairSums:
    """The sums of ``r0``, ``r1``: (N, H) true per-step rewards of the first and second segments, for
    each discount in ``gammas``; ``features``: (N, H) each, the visible per-step feature, or None."""
    r0 = np.asarray(r0, dtype=np.float64)
    r1 = np.asarray(r1, dtype=np.float64)
    if r0.shape != r1.shape or r0.ndim != 2:
        raise PrefDataError(f"teacher: reward arrays must both be (N, H), got {r0.shape} and {r1.shape}")
    if not (np.all(np.isfinite(r0)) and np.all(np.isfinite(r1))):
        raise PrefDataError("teacher: rewards contain NaN or infinite values")
    H = r0.shape[1]
    D = {}
    for gamma in gammas:
        weights = gamma ** np.arange(H - 1, -1, -1, dtype=np.float64)
        D[gamma] = (r0 @ weights, r1 @ weights)
    F = None if features is None else tuple(np.asarray(f, np.float64).sum(axis=1) for f in features)
    return PairSums(H, r0.sum(axis=1), r1.sum(axis=1), D, F)


_DRAWS = 1 << 20


def draws_below(rng: np.random.Generator, p: float | np.ndarray, n: int) -> np.ndarray:
    """(n,) bool ``rng.random(n) < p``, drawn ``_DRAWS`` at a time: the generator gives the same stream
    in pieces, and 10M pairs need no 80 MB array of uniforms. ``p``: a number or (n,) probabilities."""
    p = np.asarray(p)
    out = np.empty(n, dtype=bool)
    for a in range(0, n, _DRAWS):
        b = min(n, a + _DRAWS)
        np.less(rng.random(b - a), p if p.ndim == 0 else p[a:b], out=out[a:b])
    return out


def label_pairs(r0: np.ndarray, r1: np.ndarray, params: TeacherParams, thresholds: Thresholds,
                rng: np.random.Generator, features: tuple[np.ndarray, np.ndarray] | None = None) -> Labels:
    """Label pairs with one teacher. r0, r1: (N, H) true per-step rewards of the first and second
    segments; ``features``: (N, H) each, the visible per-step feature the ``biased`` teacher may judge
    by. Random draws come only from ``rng``: stochastic draws, mistake draws, then noise draws."""
    return label_sums(pair_sums(r0, r1, [params.gamma], features), params, thresholds, rng)


def label_sums(sums: PairSums, params: TeacherParams, thresholds: Thresholds, rng: np.random.Generator) -> Labels:
    """``label_pairs`` on the pairs' sums; ``sums.D`` must hold ``params.gamma``."""
    kept = np.ones(len(sums), dtype=bool)
    if thresholds.thres_skip > 0:
        kept = np.maximum(sums.R0, sums.R1) > thresholds.thres_skip
        sums = sums.subset(kept)  # without skips no copy: at 10M pairs each copy is 80 MB an array
    if needs_feature(params) and sums.F is None:
        raise PrefDataError(f"teacher: the {params.noise} teacher needs a visible feature of the segments, "
                            "and none is known for these observations (see prefdata.features)")
    R0, R1 = sums.R0, sums.R1
    equal = np.abs(R0 - R1) < thresholds.thres_equal
    D0, D1 = sums.D[params.gamma]
    rational_second = D0 < D1
    second = rational_second
    if not params.rational:
        p_second = 1.0 / (1.0 + np.exp(-params.beta * (D1 - D0)))
        second = draws_below(rng, p_second, len(D0))
    if params.eps_mistake > 0:
        second = second ^ draws_below(rng, params.eps_mistake, len(D0))
    second = _pair_noise(second, R0, R1, ~equal, params, rng, sums.F)
    label = one_hot(second)
    label[equal] = 0.5
    return Labels(kept=kept, label=label, oracle_label=one_hot(R0 < R1),
                  corrupted=(~equal) & (second != rational_second), equal=equal)


def gap_flip_prob(gap: np.ndarray, eps: float) -> np.ndarray:
    """The ``gap`` teacher's flip probability of each pair, p = 0.5 * exp(-gap / s), with the scale s
    chosen so that mean(p) == eps (to 1e-12 relative in s). gap: (N,) >= 0 true return gaps."""
    gap = np.asarray(gap, dtype=np.float64)
    if eps <= 0 or len(gap) == 0:
        return np.zeros(len(gap))
    if not np.any(gap > 0):
        return np.full(len(gap), 0.5)  # only ties: every label is a coin toss whatever s is
    def mean_p(log_s: float) -> float:
        return float(np.mean(0.5 * np.exp(-gap / math.exp(log_s))))
    # mean_p rises monotonically in s from (share of zero gaps)/2 to 0.5: bisect on log s.
    lo, hi = math.log(gap[gap > 0].min()) - 40.0, math.log(gap.max()) + 40.0
    if mean_p(lo) >= eps:
        return 0.5 * np.exp(-gap / math.exp(lo))
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mean_p(mid) < eps else (lo, mid)
    return 0.5 * np.exp(-gap / math.exp(0.5 * (lo + hi)))


def _pair_noise(second: np.ndarray, R0: np.ndarray, R1: np.ndarray, labelled: np.ndarray, params: TeacherParams,
                rng: np.random.Generator, features: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """``features``: (N,) each, the visible feature's sums over the two segments.
    Apply the pair-dependent corruption to the labels ``second`` of the ``labelled`` (non-equal) pairs."""
    if params.noise == "none" or params.eps_noise <= 0:
        return second
    corruption = CORRUPTIONS[params.noise]
    idx = np.flatnonzero(labelled)
    pairs = CorruptionInput(second[idx], R0[idx], R1[idx],
                            None if features is None else (features[0][idx], features[1][idx]))
    new = np.asarray(corruption.apply(pairs, params.eps_noise, rng))
    if new.shape != idx.shape or new.dtype != np.bool_:
        raise PrefDataError(f"teacher corruption {params.noise!r} returned {new.dtype} {new.shape}, not the "
                            f"({len(idx)},) bool labels of the pairs it was given")
    second = second.copy()
    second[idx] = new
    return second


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
                episode_length: int, rng: np.random.Generator, mode: str = "split",
                features: tuple[np.ndarray, np.ndarray] | None = None) -> CrowdLabels:
    """Label pairs with several annotators.

    mode ``split``: each pair goes to one annotator drawn uniformly (different pairs);
    mode ``all``: every annotator labels every pair (the paper's conflicting opinions).
    A single annotator in either mode is the ordinary one-teacher case. ``features``: (N, H) each, the
    visible per-step feature of the two segments (needed by a ``biased`` annotator only).
    """
    check_crowd(annotators, mode)
    sums = pair_sums(r0, r1, crowd_gammas(annotators), features)
    return label_crowd_sums(sums, annotators, mean_return, episode_length, rng, mode)


def check_crowd(annotators: Sequence[Annotator], mode: str) -> None:
    if not annotators:
        raise PrefDataError("teacher: a crowd needs at least one annotator")
    if mode not in ("split", "all"):
        raise PrefDataError(f"teacher: crowd mode must be 'split' or 'all', got {mode!r}")


def crowd_gammas(annotators: Sequence[Annotator]) -> list[float]:
    """The distinct discounts a crowd's annotators apply (each needs its own discounted sums)."""
    return sorted({a.params.gamma for a in annotators})


def label_crowd_sums(sums: PairSums, annotators: Sequence[Annotator], mean_return: float, episode_length: int,
                     rng: np.random.Generator, mode: str = "split") -> CrowdLabels:
    """``label_crowd`` on the pairs' sums (``pair_sums`` for every gamma of ``crowd_gammas``)."""
    check_crowd(annotators, mode)
    n, H = len(sums), sums.H
    if len(annotators) == 1 or mode == "all":
        assignment: list[np.ndarray | None] = [None] * len(annotators)
    else:
        who = rng.integers(len(annotators), size=n)
        assignment = [np.flatnonzero(who == k) for k in range(len(annotators))]
    pieces = []
    skipped = 0
    thresholds = []
    for k, (annotator, idx) in enumerate(zip(annotators, assignment)):
        th = adaptive_thresholds(annotator.params, mean_return, H, episode_length)
        thresholds.append(th)
        out = label_sums(sums if idx is None else sums.subset(idx), annotator.params, th, rng)
        skipped += out.n_skipped
        kept_idx = np.flatnonzero(out.kept) if idx is None else idx[out.kept]
        pieces.append((kept_idx, np.full(len(kept_idx), k, np.int32), out))
    if len(pieces) == 1:
        # One annotator's rows are already in pair order: no sort, no reordered copies.
        kept_idx, who_k, out = pieces[0]
        return CrowdLabels(pair=kept_idx.astype(np.int64, copy=False), annotator=who_k, label=out.label,
                           oracle_label=out.oracle_label, corrupted=out.corrupted, n_skipped=skipped,
                           thresholds=thresholds)
    pair = np.concatenate([p[0] for p in pieces]).astype(np.int64)
    order = np.lexsort((np.concatenate([p[1] for p in pieces]), pair))
    return CrowdLabels(
        pair=pair[order],
        annotator=np.concatenate([p[1] for p in pieces])[order],
        label=np.concatenate([p[2].label for p in pieces])[order],
        oracle_label=np.concatenate([p[2].oracle_label for p in pieces])[order],
        corrupted=np.concatenate([p[2].corrupted for p in pieces])[order],
        n_skipped=skipped, thresholds=thresholds)


# ------------------------------------------------------------------------------ command-line options

def add_teacher_args(p: argparse.ArgumentParser, default: str | None = "oracle") -> None:
    p.add_argument("--teacher", default=default, metavar="SPEC",
                   help=f"simulated teacher: a preset ({', '.join(PRESETS)}), key=value pairs "
                        "(beta, gamma, eps_mistake, eps_skip, eps_equal), or a preset with overrides, "
                        "e.g. 'mistake,eps_mistake=0.2' or 'beta=1,gamma=0.9'"
                        + ("" if default is None else " (default: %(default)s)"))
    p.add_argument("--annotator", action="append", default=None, metavar="[NAME:]SPEC",
                   help="add an annotator to a crowd (repeat); each is a teacher spec, optionally named "
                        "as 'alice:mistake'; names must differ. Overrides --teacher")
    p.add_argument("--crowd", choices=("split", "all"), default="split",
                   help="with several annotators: 'split' gives each pair to one annotator, "
                        "'all' has every annotator label every pair (default: %(default)s)")


def annotators_from_args(args: argparse.Namespace) -> list[Annotator]:
    if args.annotator:
        out: list[Annotator] = []
        for k, item in enumerate(args.annotator):
            name, sep, spec = item.partition(":")
            if not sep:
                name, spec = f"annotator{k}-{item}", item
            if any(a.name == name for a in out):
                raise PrefDataError(f"--annotator: the name {name!r} is given twice; every annotator needs its own")
            out.append(Annotator(name=name, params=parse_teacher(spec)))
        return out
    if args.teacher is None:
        raise PrefDataError("no teacher given; use --teacher")
    params = parse_teacher(args.teacher)
    return [Annotator(name=params.name, params=params)]
