"""evaluate_model on a synthetic dataset with hand-made reward models of known quality."""

import numpy as np
import pytest

from eval.evaluation import EvalConfig, evaluate_model
from eval.pairs import heldout_pairs
from prefdata.common.errors import PrefDataError
from prefdata.format import load
from prefdata.generate import GenerateConfig, generate
from prefdata.synthetic import SyntheticSource, true_reward
from prefdata.teachers import Annotator, parse_teacher


class FunctionModel:
    """A reward model given by a function of (obs, act); P(second) = sigmoid(R1 - R0)."""

    def __init__(self, fn, obs_dim=8, act_dim=2):
        self.fn, self.obs_dim, self.act_dim = fn, obs_dim, act_dim

    def predict(self, obs, act):
        return self.fn(obs, act)

    def preference_prob(self, obs0, act0, obs1, act1):
        d = self.fn(obs1, act1).sum(-1).astype(np.float64) - self.fn(obs0, act0).sum(-1)
        return 1.0 / (1.0 + np.exp(-d))


def _dataset(tmp_path, teacher="mistake", heldout=30, name="d.h5"):
    params = parse_teacher(teacher)
    config = GenerateConfig(n_pairs=200, annotators=[Annotator(params.name, params)], n_pool_episodes=5,
                            n_heldout=heldout, seed=3)
    return generate(SyntheticSource(episode_length=100), config, tmp_path / name)


def test_perfect_reward_has_rank_correlation_one_and_no_accuracy_gap(tmp_path):
    with load(_dataset(tmp_path)) as ds:
        r = evaluate_model(FunctionModel(true_reward), ds, EvalConfig(n_pairs=500))
    assert r["n_episodes"] == 30 and r["n_pairs"] == 500
    assert r["spearman_episode"] == pytest.approx(1.0)
    assert r["pearson_episode"] == pytest.approx(1.0)
    assert r["spearman_step"] == pytest.approx(1.0)
    assert r["accuracy_oracle"] == 1.0 and r["accuracy_oracle_gap"] == 0.0
    assert r["accuracy_labels_gap"] == 0.0
    # the mistake teacher (eps 0.1) disagrees with the true reward on about a tenth of the pairs
    assert 0.85 < r["accuracy_labels"] < 0.95
    for key in ("ece", "ece_bins", "nll", "brier", "n_pairs"):
        assert key in r


def test_noise_reward_is_uninformative(tmp_path):
    rng_dir = np.random.default_rng(5).standard_normal(8)

    def noise(obs, act):  # a fast-oscillating function unrelated to the task's reward
        return np.sin(97.0 * (obs @ rng_dir) + 13.0 * act[..., 0]).astype(np.float32)

    with load(_dataset(tmp_path)) as ds:
        r = evaluate_model(FunctionModel(noise), ds, EvalConfig(n_pairs=2000))
    assert abs(r["spearman_step"]) < 0.05
    assert abs(r["accuracy_oracle"] - 0.5) < 0.05
    assert r["accuracy_oracle_gap"] > 0.4


def test_pairs_are_fresh_reproducible_and_labelled_by_the_datasets_teacher(tmp_path):
    with load(_dataset(tmp_path, teacher="mistake,eps_mistake=0.3")) as ds:
        a = heldout_pairs(ds, 1000, seed=0)
        b = heldout_pairs(ds, 1000, seed=0)
        np.testing.assert_array_equal(a.steps, b.steps)
        assert a.steps.max() < ds.heldout.n_steps
        disagree = np.mean(a.label[:, 1] != a.oracle_label[a.label_kept, 1])
        assert 0.25 < disagree < 0.35


def test_mismatched_dims_and_missing_heldout_are_clear_errors(tmp_path):
    with load(_dataset(tmp_path)) as ds:
        with pytest.raises(PrefDataError, match="obs_dim"):
            evaluate_model(FunctionModel(true_reward, obs_dim=5), ds)
    with load(_dataset(tmp_path, heldout=0, name="noheld.h5")) as ds:
        with pytest.raises(PrefDataError, match="held-out"):
            evaluate_model(FunctionModel(true_reward), ds)
