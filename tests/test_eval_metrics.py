"""Metrics and calibration on hand-made cases with known answers."""

import math

import numpy as np
import pytest
from sklearn.calibration import calibration_curve

from eval.calibration import probabilistic_scores, reliability
from eval.compare import CompareConfig, compare_results, iqm, summarize
from eval.metrics import pair_accuracy, return_correlations, step_spearman
from prefdata.common.errors import PrefDataError
from prefdata.teachers import one_hot


def test_identical_and_monotone_returns_give_rank_correlation_one():
    true = np.random.default_rng(0).normal(size=100)
    assert return_correlations(true, true)["spearman_episode"] == pytest.approx(1.0)
    corr = return_correlations(true, np.exp(true))  # monotone, not linear
    assert corr["spearman_episode"] == pytest.approx(1.0)
    assert corr["pearson_episode"] < 0.99
    assert return_correlations(true, -true)["spearman_episode"] == pytest.approx(-1.0)


def test_shuffled_rewards_have_near_zero_correlation():
    rng = np.random.default_rng(1)
    true = rng.normal(size=4000)
    shuffled = rng.permutation(true)
    assert abs(return_correlations(true, shuffled)["spearman_episode"]) < 0.06
    assert abs(step_spearman(true, shuffled)) < 0.06


def test_constant_prediction_gives_nan_not_error():
    assert math.isnan(return_correlations(np.arange(5.0), np.ones(5))["spearman_episode"])


def test_pair_accuracy_skips_equal_labels_and_counts_them():
    label = np.array([[0, 1], [1, 0], [0.5, 0.5], [0, 1]], dtype=np.float32)
    p = np.array([0.9, 0.2, 0.99, 0.4])
    acc, n = pair_accuracy(p, label)
    assert n == 3
    assert acc == pytest.approx(2 / 3)


def test_constant_p_matching_base_rate_has_zero_ece():
    second = np.zeros(100, dtype=bool)
    second[:70] = True
    label = one_hot(second)
    rel = reliability(np.full(100, 0.7), label, n_bins=10)
    assert rel.ece == pytest.approx(0.0, abs=1e-12)
    assert rel.count.sum() == 100 and (rel.count > 0).sum() == 1
    # the same labels with an overconfident 0.9: accuracy 0.7 at confidence 0.9
    over = reliability(np.full(100, 0.9), label)
    assert over.ece == pytest.approx(0.2) and over.overconfidence == pytest.approx(0.2)
    # an underconfident 0.6: accuracy 0.7 at confidence 0.6
    assert reliability(np.full(100, 0.6), label).overconfidence == pytest.approx(-0.1)
    # predicting the first segment with confidence 0.7 is right only 30% of the time
    assert reliability(np.full(100, 0.3), label).ece == pytest.approx(0.4)


def test_reliability_bins_agree_with_sklearn_calibration_curve():
    rng = np.random.default_rng(2)
    p = rng.uniform(0, 1, 5000)
    second = rng.uniform(size=5000) < 0.5 + 0.4 * (p - 0.5)  # overconfident on purpose
    rel = reliability(p, one_hot(second), n_bins=5)
    # top-label confidence c in [0.5, 1] mapped to [0, 1] is what calibration_curve bins uniformly
    conf = np.maximum(p, 1 - p)
    correct = (p > 0.5) == second
    acc_sk, conf_sk = calibration_curve(correct, 2 * conf - 1, n_bins=5, strategy="uniform")
    np.testing.assert_allclose(rel.accuracy[rel.count > 0], acc_sk, atol=1e-9)
    np.testing.assert_allclose(2 * rel.confidence[rel.count > 0] - 1, conf_sk, atol=1e-9)
    assert rel.ece > 0.05


def test_nll_and_brier_of_confident_correct_and_wrong_models():
    label = one_hot(np.array([True, False, True, True]))
    right = probabilistic_scores(np.array([0.99, 0.01, 0.99, 0.99]), label)
    wrong = probabilistic_scores(np.array([0.01, 0.99, 0.01, 0.01]), label)
    assert right["nll"] == pytest.approx(-math.log(0.99))
    assert right["brier"] == pytest.approx(0.01 ** 2)
    assert wrong["nll"] > 4 and wrong["brier"] == pytest.approx(0.99 ** 2)
    with pytest.raises(PrefDataError):
        probabilistic_scores(np.array([1.5, 0, 0, 0]), label)


def test_iqm_and_bootstrap_summary():
    x = np.array([0.0, 1.0, 2.0, 3.0, 100.0, 5.0, 6.0, 7.0])
    assert iqm(x) == pytest.approx(np.mean([2.0, 3.0, 5.0, 6.0]))
    s = summarize(x)
    assert s["n"] == 8 and s["mean"] == pytest.approx(x.mean()) and s["std"] == pytest.approx(x.std(ddof=1))
    assert s["ci_low"] < s["mean"] < s["ci_high"]
    assert s["iqm_ci_low"] <= s["iqm"] <= s["iqm_ci_high"]
    assert summarize(x) == s  # seeded bootstrap: reproducible
    assert summarize([0.5, None, float("nan")])["n_missing"] == 2


def _result(method, seed, sha, rho, env="walker", teacher="mistake"):
    return {"run": f"{method}-{seed}", "method": method, "seed": seed, "dataset_sha256": sha, "env": env,
            "teacher": teacher, "spearman_episode": rho}


def test_compare_groups_by_method_and_dataset_and_pairs_by_seed():
    results = []
    for seed in range(5):
        results.append(_result("none", seed, f"d{seed}", 0.5 + 0.01 * seed))
        results.append(_result("beta=8", seed, f"d{seed}", 0.6 + 0.01 * seed + (0.02 if seed == 3 else 0)))
        results.append(_result("none", seed, f"c{seed}", 0.3, env="cheetah"))
    out = compare_results(results, CompareConfig(metrics=("spearman_episode",)))
    cells = {(g["dataset"], g["method"]): g for g in out["groups"]}
    assert set(cells) == {("walker/mistake", "none"), ("walker/mistake", "beta=8"), ("cheetah/mistake", "none")}
    assert cells[("walker/mistake", "none")]["metrics"]["spearman_episode"]["mean"] == pytest.approx(0.52)
    (paired,) = out["paired"]
    d = paired["metrics"]["spearman_episode"]
    assert paired["n_pairs"] == 5 and d["mean"] == pytest.approx(0.104)
    assert sorted(d["values"]) == pytest.approx([0.1, 0.1, 0.1, 0.1, 0.12])
    assert 0.1 - 1e-9 <= d["ci_low"] <= d["ci_high"] <= 0.12 + 1e-9
    with pytest.raises(PrefDataError):
        compare_results([])
