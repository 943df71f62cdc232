"""EPIC distance (eval.epic) on rewards with known answers, and as reward-eval reports it."""

import numpy as np
import pytest

from eval.epic import epic_distance, state_action
from prefdata.episodes import EpisodeSet
from prefdata.synthetic import true_reward


@pytest.fixture(scope="module")
def episodes():
    rng = np.random.default_rng(0)
    n = 600
    return EpisodeSet(obs=rng.standard_normal((n, 4)).astype(np.float32),
                      act=rng.uniform(-1, 1, (n, 2)).astype(np.float32), reward=np.zeros(n, np.float32),
                      offsets=np.array([0, 200, 400, 600]), source_policy=np.array(["x"] * 3),
                      source_seed=np.arange(3))


def base(s, a, s2):
    return true_reward(s, a).astype(np.float64)


def potential(s):
    return np.sin(s[:, 0]) + s[:, 1] ** 2


def test_potential_shaping_is_invisible_and_negation_is_the_maximum(episodes):
    def shaped(s, a, s2):  # R + gamma phi(s') - phi(s), with EPIC's own gamma
        return 3.0 * base(s, a, s2) + 0.99 * potential(s2) - potential(s) + 7.0

    assert epic_distance(base, shaped, episodes, np.random.default_rng(1)) == pytest.approx(0.0, abs=1e-6)
    assert epic_distance(base, lambda s, a, s2: -base(s, a, s2), episodes,
                         np.random.default_rng(1)) == pytest.approx(1.0, abs=1e-6)


def test_an_unrelated_reward_lies_in_between(episodes):
    other = state_action(lambda s, a: np.cos(3 * s[:, 2]) * a[:, 0])
    d = epic_distance(base, other, episodes, np.random.default_rng(1))
    assert 0.5 < d < 0.9  # uncorrelated canonical rewards: sqrt(1/2) ~ 0.71
