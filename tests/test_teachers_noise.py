"""The pair-dependent teachers beyond B-Pref (gap, biased, adversarial) against hand-computed cases."""

import json
import math
import subprocess

import numpy as np
import pytest

from prefdata.common.errors import PrefDataError
from prefdata.features import describe, visible_feature
from prefdata.teachers import PRESETS, adaptive_thresholds, gap_flip_prob, label_pairs, parse_teacher


def label(r0, r1, spec, features=None, seed=0):
    params = parse_teacher(spec)
    th = adaptive_thresholds(params, 10.0, np.asarray(r0).shape[1], 10)
    return label_pairs(np.asarray(r0, float), np.asarray(r1, float), params, th, np.random.default_rng(seed),
                       features)


def test_presets_and_eps_alias():
    assert PRESETS["gap"].eps_noise == 0.1 and PRESETS["gap"].noise == "gap"
    assert parse_teacher("adversarial,eps=0.2").eps_noise == 0.2
    assert parse_teacher("mistake,eps=0.3").eps_mistake == 0.3
    with pytest.raises(PrefDataError, match="eps= needs a preset"):
        parse_teacher("eps=0.2")
    with pytest.raises(PrefDataError, match="below 0.5"):
        parse_teacher("gap,eps=0.5")


def test_b_pref_teachers_keep_their_attributes():
    assert "noise" not in PRESETS["mistake"].to_dict()
    assert PRESETS["biased"].to_dict()["noise"] == "biased"


def test_adversarial_flips_the_largest_gaps_exactly():
    # gaps 1, 4, 2, 3, 0.5 (sums of two steps); eps 0.4 of 5 pairs -> the 2 largest: pairs 1 and 3.
    r0 = [[0.5, 0.5], [0.0, 0.0], [1.0, 1.0], [0.0, 0.0], [0.25, 0.25]]
    r1 = [[0.0, 0.0], [2.0, 2.0], [0.0, 0.0], [1.5, 1.5], [0.5, 0.5]]
    out = label(r0, r1, "adversarial,eps=0.4")
    np.testing.assert_array_equal(out.corrupted, [False, True, False, True, False])
    np.testing.assert_array_equal(out.label[:, 1], [0, 0, 0, 0, 1])  # oracle: 0 1 0 1 1, pairs 1, 3 flipped


def test_adversarial_skips_equal_pairs():
    params = parse_teacher("adversarial,eps=0.5,eps_equal=0.5")  # margin 2 * 10 / 10 = 2 -> thres_equal 1
    th = adaptive_thresholds(params, 10.0, 2, 10)
    out = label_pairs(np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]), np.array([[0.25, 0.25], [3.0, 3.0], [1.0, 1.0]]),
                      params, th, np.random.default_rng(0))
    # pair 0 is equal (gap 0.5 < 1); of the two labelled pairs (gaps 6 and 2) round(0.5 * 2) = 1 flips: pair 1
    np.testing.assert_array_equal(out.equal, [True, False, False])
    np.testing.assert_array_equal(out.corrupted, [False, True, False])


def test_gap_flip_probability_by_hand():
    gap = np.array([0.0, 1.0, 2.0, 3.0])
    p = gap_flip_prob(gap, 0.2)
    assert p.mean() == pytest.approx(0.2, rel=1e-9)
    assert p[0] == 0.5 and np.all(np.diff(p) < 0)
    # p = 0.5 exp(-g / s): the ratio of successive gaps is exp(-1 / s), the same for each step
    ratio = p[1:] / p[:-1]
    np.testing.assert_allclose(ratio, ratio[0])
    s = -1.0 / math.log(ratio[0])
    assert 0.125 * (1 + sum(math.exp(-g / s) for g in (1.0, 2.0, 3.0))) == pytest.approx(0.2, rel=1e-9)
    np.testing.assert_array_equal(gap_flip_prob(gap, 0.0), 0.0)


def test_gap_realised_rate_matches_eps_and_hits_hard_pairs():
    rng = np.random.default_rng(1)
    r0, r1 = rng.normal(size=(20000, 5)), rng.normal(size=(20000, 5))
    out = label(r0, r1, "gap,eps=0.2", seed=2)
    assert out.corrupted.mean() == pytest.approx(0.2, abs=0.01)
    gap = np.abs(r0.sum(1) - r1.sum(1))
    hard = gap < np.quantile(gap, 0.25)
    assert out.corrupted[hard].mean() > 2 * out.corrupted[~hard].mean()


def test_biased_judges_by_the_feature_when_drawn():
    r0, r1 = [[1.0], [1.0], [0.0]], [[0.0], [0.0], [1.0]]  # oracle: first, first, second
    f0, f1 = np.array([[0.0], [5.0], [9.0]]), np.array([[1.0], [2.0], [0.0]])  # feature: second, first, first
    all_feature = label(r0, r1, "biased,eps=1", (f0, f1))
    np.testing.assert_array_equal(all_feature.label[:, 1], [1, 0, 0])
    np.testing.assert_array_equal(all_feature.corrupted, [True, False, True])
    none = label(r0, r1, "biased,eps=0", (f0, f1))
    assert not none.corrupted.any()
    with pytest.raises(PrefDataError, match="visible feature"):
        label(r0, r1, "biased,eps=0.5")


def test_visible_features_by_observation_keys():
    obs = np.arange(2 * 24, dtype=float).reshape(2, 24)
    walker = ["orientations[14]", "height[1]", "velocity[9]"]
    np.testing.assert_array_equal(visible_feature(walker, obs), obs[:, 14])
    mw = np.zeros((1, 39))
    mw[0, 0:3], mw[0, 4:7] = [1, 0, 0], [1, 3, 4]
    np.testing.assert_allclose(visible_feature(["metaworld[39]"], mw), [-5.0])
    assert describe(["observations"]) is None
    with pytest.raises(PrefDataError, match="no visible feature"):
        visible_feature(["observations[3]"], np.zeros((1, 3)))


@pytest.mark.parametrize("teacher,rate", [("gap", 0.2), ("adversarial", 0.2)])
def test_info_reports_the_realised_flip_rate(tmp_path, teacher, rate):
    spec = f"{teacher},eps={rate}"
    subprocess.run(["prefdata", "generate", "--env", "synthetic", "--n", "500", "--teacher", spec,
                    "--out", "d.h5"], cwd=tmp_path, check=True, capture_output=True)
    info = json.loads(subprocess.run(["prefdata", "info", "d.h5", "--json"], cwd=tmp_path, check=True,
                                     capture_output=True, text=True).stdout)
    assert info["n_corrupted"] == pytest.approx(rate * info["n_pairs"], abs=0.05 * info["n_pairs"])
