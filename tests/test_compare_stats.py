"""Paired Wilcoxon tests and rliable's across-task aggregates in reward-eval compare, on known answers."""

import math

import numpy as np
import pytest

from eval.compare import CompareConfig, compare_results, format_table
from eval.stats import iqm_over_tasks, probability_of_improvement, stratified_bootstrap_ci, wilcoxon_p


def test_known_answers():
    assert wilcoxon_p(np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])) == pytest.approx(2 / 64)  # exact: all six positive
    assert math.isnan(wilcoxon_p(np.zeros(5)))
    assert iqm_over_tasks([np.array([0.0, 1.0, 2.0, 100.0]), np.array([3.0, 4.0, 5.0, -100.0])]) == pytest.approx(2.5)
    better, worse = [np.array([2.0, 3.0])] * 2, [np.array([0.0, 1.0])] * 2
    assert probability_of_improvement(better, worse) == 1.0
    assert probability_of_improvement(worse, worse) == 0.5
    assert probability_of_improvement(better, worse, lower_is_better=True) == 0.0
    low, high = stratified_bootstrap_ci(iqm_over_tasks, [better], 200, 0.95, np.random.default_rng(0))
    assert 2.0 <= low <= high <= 3.0


def result(method, env, seed, spearman):
    return {"method": method, "env": env, "teacher": "mistake", "seed": seed, "dataset_sha256": env,
            "spearman_episode": spearman, "accuracy_oracle": 0.8, "ece": 0.1, "epic": 0.3}


def test_compare_pairs_seeds_and_aggregates_over_tasks():
    rows = []
    for env in ("a", "b"):
        for seed in range(6):
            rows.append(result("none", env, seed, 0.5 + 0.01 * seed))
            rows.append(result("coteach", env, seed, 0.6 + 0.01 * seed + 0.001 * seed ** 2))
    out = compare_results(rows, CompareConfig(n_resamples=200, aggregate_resamples=200))
    paired = {(g["dataset"], g["method"]): g for g in out["paired"]}
    assert paired[("a/mistake", "coteach")]["metrics"]["spearman_episode"]["wilcoxon_p"] == pytest.approx(2 / 64)
    across = {e["method"]: e for e in out["across_tasks"]}
    row = across["coteach"]["metrics"]["spearman_episode"]
    assert row["prob_improvement"] > 0.9 and row["iqm_ci"][0] <= row["iqm"] <= row["iqm_ci"][1]
    assert across["coteach"]["metrics"]["ece"]["prob_improvement"] == 0.5  # equal everywhere
    assert "across tasks" in format_table(out)


def test_iqm_is_scipys_trim_mean_bit_for_bit():
    from scipy import stats

    rng = np.random.default_rng(1)
    for _ in range(300):
        scores = [rng.standard_normal(rng.integers(1, 9)) for _ in range(rng.integers(1, 6))]
        assert iqm_over_tasks(scores) == float(stats.trim_mean(np.concatenate(scores), 0.25))
    assert np.isnan(iqm_over_tasks([np.array([1.0, np.nan])]))  # NaN goes to scipy, which propagates it


def test_the_one_bootstrap_is_scipys_percentile_interval():
    """``eval.stats.bootstrap_ci`` draws what ``scipy.stats.bootstrap`` draws from the same generator
    and takes the same percentiles: compare's intervals did not move when it replaced scipy's."""
    from scipy import stats

    from eval.stats import bootstrap_ci, iqm

    for n in (2, 5, 37):
        x = np.random.default_rng(n).normal(size=n)
        for statistic in (np.mean, iqm):
            ours = bootstrap_ci(x, np.random.default_rng(7), statistic, 2000, 0.9)
            ref = stats.bootstrap((x,), statistic, n_resamples=2000, confidence_level=0.9, method="percentile",
                                  vectorized=True, axis=-1, rng=np.random.default_rng(7)).confidence_interval
            np.testing.assert_allclose(ours, (ref.low, ref.high), rtol=1e-12, atol=1e-15)
    assert all(math.isnan(v) for v in bootstrap_ci(np.array([1.0]), np.random.default_rng(0)))
    assert bootstrap_ci(np.array([2.0, 2.0, 2.0]), np.random.default_rng(0)) == (2.0, 2.0)


def test_every_direction_comes_from_the_one_declaration():
    from eval.registry import METRICS, lower_is_better, metric

    lower = {name for name, m in METRICS.items() if m.lower_is_better}
    assert {"ece", "nll", "brier", "epic", "ece_labels", "nll_labels", "brier_labels"} <= lower
    assert not lower & {"spearman_episode", "accuracy_oracle", "policy_score"}
    assert lower_is_better("best_ece") and not lower_is_better("early_spearman_episode")
    assert metric("ece").better(0.05, 0.1) and metric("spearman_episode").better(0.9, 0.8)
