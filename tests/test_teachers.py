"""Each B-Pref teacher against hand-computed cases, and statistics with fixed seeds."""

import math

import numpy as np
import pytest

from prefdata.common.errors import PrefDataError
from prefdata.teachers import PRESETS, Annotator, TeacherParams, adaptive_thresholds, label_crowd, label_pairs, parse_teacher


def thresholds(params, mean_return=10.0, H=2, T=10):
    return adaptive_thresholds(params, mean_return, H, T)


def test_oracle_hand_cases(rng):
    r0 = np.array([[1.0, 1.0], [0.0, 0.0], [0.5, 0.5]])
    r1 = np.array([[0.0, 0.0], [1.0, 1.0], [0.25, 0.75]])  # last pair: exact tie
    out = label_pairs(r0, r1, PRESETS["oracle"], thresholds(PRESETS["oracle"]), rng)
    np.testing.assert_array_equal(out.label, [[1, 0], [0, 1], [1, 0]])  # a tie goes to the first segment
    np.testing.assert_array_equal(out.oracle_label, out.label)
    assert not out.corrupted.any() and out.kept.all()


def test_adaptive_thresholds_apply_eps_once():
    th = adaptive_thresholds(TeacherParams(eps_skip=0.5, eps_equal=0.25), mean_return=400.0,
                             segment_length=50, episode_length=1000)
    assert th.margin == pytest.approx(20.0)
    assert th.thres_skip == pytest.approx(10.0)
    assert th.thres_equal == pytest.approx(5.0)


def test_skip_drops_pairs_where_both_returns_are_at_or_below_threshold(rng):
    params = TeacherParams(eps_skip=0.5)  # margin = 10 * 2 / 10 = 2 -> thres_skip = 1
    r0 = np.array([[0.25, 0.25], [0.25, 0.25], [0.5, 0.5], [2.0, 0.0]])
    r1 = np.array([[0.5, 0.5], [0.75, 0.75], [0.25, 0.25], [0.0, 0.0]])
    out = label_pairs(r0, r1, params, thresholds(params), rng)
    # max returns: 1.0 (dropped: at the threshold), 1.5, 1.0 (dropped), 2.0
    np.testing.assert_array_equal(out.kept, [False, True, False, True])
    assert out.n_skipped == 2
    np.testing.assert_array_equal(out.label, [[0, 1], [1, 0]])


def test_skip_everything_leaves_nothing(rng):
    params = TeacherParams(eps_skip=1.0)
    out = label_pairs(np.zeros((3, 2)), np.zeros((3, 2)), params, thresholds(params), rng)
    assert out.n_skipped == 3 and len(out.label) == 0


def test_equal_within_threshold_overrides_mistakes(rng):
    params = TeacherParams(eps_equal=0.5, eps_mistake=1.0)  # thres_equal = 1; every label flipped
    r0 = np.array([[1.0, 1.0], [0.0, 0.0]])
    r1 = np.array([[1.0, 0.5], [2.0, 2.0]])  # |diff| = 0.5 < 1 (equal), 4 (not)
    out = label_pairs(r0, r1, params, thresholds(params), rng)
    np.testing.assert_array_equal(out.label, [[0.5, 0.5], [1, 0]])  # second flipped to 'first'
    np.testing.assert_array_equal(out.equal, [True, False])
    np.testing.assert_array_equal(out.corrupted, [False, True])


def test_myopic_weights_last_step_most(rng):
    params = TeacherParams(gamma=0.5)
    r0 = np.array([[1.0, 0.0, 0.0]])  # discounted: 1 * 0.25 = 0.25, undiscounted 1
    r1 = np.array([[0.0, 0.0, 0.3]])  # discounted: 0.3 * 1 = 0.3, undiscounted 0.3
    out = label_pairs(r0, r1, params, thresholds(params, H=3), rng)
    np.testing.assert_array_equal(out.label, [[0, 1]])
    np.testing.assert_array_equal(out.oracle_label, [[1, 0]])
    assert not out.corrupted.any()  # myopia is the teacher's own view, not a random corruption


def test_equal_mask_uses_undiscounted_sums(rng):
    params = TeacherParams(gamma=0.1, eps_equal=0.5)  # thres_equal = 1 (H=2, T=10, mean 10)
    r0 = np.array([[0.9, 0.0]])
    r1 = np.array([[0.0, 0.0]])  # undiscounted diff 0.9 < 1 -> equal even though discounted diff is 0.09
    out = label_pairs(r0, r1, params, thresholds(params), rng)
    np.testing.assert_array_equal(out.label, [[0.5, 0.5]])


def test_mistake_flip_rate_with_fixed_seed():
    n = 40000
    g = np.random.default_rng(1)
    r0, r1 = g.random((n, 5)), g.random((n, 5))
    params = parse_teacher("mistake,eps_mistake=0.2")
    out = label_pairs(r0, r1, params, thresholds(params, H=5), np.random.default_rng(2))
    flipped = np.argmax(out.label, 1) != np.argmax(out.oracle_label, 1)
    assert abs(flipped.mean() - 0.2) < 0.01
    np.testing.assert_array_equal(flipped, out.corrupted)


def test_stochastic_follows_bradley_terry_with_fixed_seed():
    n = 40000
    r0 = np.zeros((n, 2))
    r1 = np.full((n, 2), 0.5)  # D1 - D0 = 1 -> P(second) = sigmoid(beta * 1)
    params = parse_teacher("stochastic")
    out = label_pairs(r0, r1, params, thresholds(params), np.random.default_rng(3))
    expected = 1 / (1 + math.exp(-1.0))
    assert abs(out.label[:, 1].mean() - expected) < 0.01
    np.testing.assert_array_equal(out.corrupted, out.label[:, 1] == 0)


def test_same_generator_seed_same_labels():
    g = np.random.default_rng(5)
    r0, r1 = g.random((100, 4)), g.random((100, 4))
    params = parse_teacher("beta=2,eps_mistake=0.3")
    a = label_pairs(r0, r1, params, thresholds(params, H=4), np.random.default_rng(9))
    b = label_pairs(r0, r1, params, thresholds(params, H=4), np.random.default_rng(9))
    np.testing.assert_array_equal(a.label, b.label)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_by_name(name):
    p = parse_teacher(name)
    assert p == PRESETS[name]


def test_preset_table_matches_bpref():
    assert PRESETS["mistake"].eps_mistake == 0.1 and PRESETS["mistake"].rational
    assert PRESETS["stochastic"].beta == 1.0
    assert PRESETS["skip"].eps_skip == 0.1
    assert PRESETS["myopic"].gamma == 0.9
    assert PRESETS["equal"].eps_equal == 0.1
    assert parse_teacher("noisy") == PRESETS["stochastic"]


def test_custom_combination_and_override():
    p = parse_teacher("beta=1,gamma=0.9,eps_mistake=0.2")
    assert (p.beta, p.gamma, p.eps_mistake, p.eps_skip, p.eps_equal) == (1.0, 0.9, 0.2, 0.0, 0.0)
    q = parse_teacher("equal,eps_equal=0.3")
    assert q.eps_equal == 0.3 and q.rational


@pytest.mark.parametrize("spec, needle", [
    ("sleepy", "unknown teacher"), ("eps_mistake=1.5", "eps_mistake"), ("eps_skip=-0.1", "eps_skip"),
    ("gamma=0", "gamma"), ("gamma=1.1", "gamma"), ("beta=-1", "beta"), ("beta=x", "number"),
    ("delta=1", "unknown parameter"), ("mistake,equal", "more than one preset"), ("", "empty"),
])
def test_bad_teacher_specs(spec, needle):
    with pytest.raises(PrefDataError, match=needle):
        parse_teacher(spec)


def test_nan_rewards_rejected(rng):
    r = np.array([[np.nan, 0.0]])
    with pytest.raises(PrefDataError, match="NaN"):
        label_pairs(r, r, PRESETS["oracle"], thresholds(PRESETS["oracle"]), rng)


def test_crowd_all_labels_every_pair_per_annotator():
    g = np.random.default_rng(0)
    r0, r1 = g.random((50, 3)), g.random((50, 3))
    crowd = [Annotator("a", PRESETS["oracle"]), Annotator("b", parse_teacher("mistake,eps_mistake=1"))]
    out = label_crowd(r0, r1, crowd, 10.0, 30, np.random.default_rng(1), mode="all")
    assert len(out.pair) == 100
    for k in (0, 1):
        assert np.array_equal(np.sort(out.pair[out.annotator == k]), np.arange(50))
    a, b = out.label[out.annotator == 0], out.label[out.annotator == 1]
    np.testing.assert_array_equal(a, 1 - b)  # b always flips: the paper's conflicting opinions


def test_crowd_split_gives_each_pair_to_one_annotator():
    g = np.random.default_rng(0)
    r0, r1 = g.random((300, 3)), g.random((300, 3))
    crowd = [Annotator("a", PRESETS["oracle"]), Annotator("b", PRESETS["mistake"]), Annotator("c", PRESETS["equal"])]
    out = label_crowd(r0, r1, crowd, 10.0, 30, np.random.default_rng(1), mode="split")
    np.testing.assert_array_equal(np.sort(out.pair), np.arange(300))
    counts = np.bincount(out.annotator, minlength=3)
    assert counts.min() > 70
    assert not out.corrupted[out.annotator == 0].any()
