"""RUNE: the bonus weight decays as beta_0 (1 - rho)^t; the bonus is the ensemble's std of r(s, a)."""

import importlib
import math

import numpy as np
import pytest
import torch

from prefdata.common.errors import PrefDataError
from prefdata.rl.buffer import Batch
from reward_learning.model import RewardEnsemble
from reward_learning.online.rune import RuneSchedule, disagreement, with_bonus


def test_weight_decays_as_table_4_states():
    s = RuneSchedule()
    assert (s.beta0, s.rho) == (0.05, 1e-5)
    for t in (0, 1, 1000, 100_000, 1_000_000):
        assert s.weight(t) == pytest.approx(0.05 * math.exp(t * math.log1p(-1e-5)), rel=1e-9)
    assert s.weight(100_000) == pytest.approx(0.05 / math.e, rel=1e-4)  # (1 - 1e-5)^1e5 ~ 1/e
    weights = [s.weight(t) for t in range(0, 50_000, 5_000)]
    assert all(a > b for a, b in zip(weights, weights[1:]))
    assert RuneSchedule(beta0=0.1, rho=0.0).weight(10**6) == 0.1


@pytest.mark.parametrize("kw", [{"beta0": -1.0}, {"rho": 1.0}, {"rho": -0.1}, {"beta0": float("nan")}])
def test_bad_schedules_are_refused(kw):
    with pytest.raises(PrefDataError):
        RuneSchedule(**kw)


def _ensemble(seed=0):
    model = RewardEnsemble(in_dim=5, hidden=8, layers=2, members=3)
    model.reset_parameters(torch.Generator().manual_seed(seed))
    return model


def _batch(n=16):
    g = torch.Generator().manual_seed(1)
    return Batch(torch.randn(n, 3, generator=g), torch.rand(n, 2, generator=g) * 2 - 1,
                 torch.randn(n, 1, generator=g), torch.randn(n, 3, generator=g), torch.ones(n, 1))


def test_bonus_is_the_members_std_times_the_weight():
    model, batch = _ensemble(), _batch()
    with torch.no_grad():
        members = model.all_members(torch.cat([batch.obs, batch.act], dim=-1)).numpy()  # (M, B)
    expected_std = members.std(axis=0)  # population std over the 3 members
    assert np.allclose(disagreement(model, batch.obs, batch.act).squeeze(-1).numpy(), expected_std, atol=1e-6)
    out = with_bonus(batch, model, 0.05)
    assert np.allclose((out.reward - batch.reward).squeeze(-1).numpy(), 0.05 * expected_std, atol=1e-6)
    assert torch.equal(out.obs, batch.obs) and torch.equal(out.next_obs, batch.next_obs)


def test_agreeing_members_give_no_bonus():
    model, batch = _ensemble(), _batch()
    with torch.no_grad():
        for w in list(model.weights) + list(model.biases):
            w[1:] = w[0]
    assert torch.allclose(with_bonus(batch, model, 0.05).reward, batch.reward)


@pytest.mark.slow
def test_a_short_online_run_adds_the_decaying_bonus_to_every_learned_reward_update(tmp_path, monkeypatch):
    ft = importlib.import_module("reward_learning.online.finetune")  # the module, whatever the package re-exports
    methods = importlib.import_module("reward_learning.online.methods")  # where the agent methods live

    seen = []

    def spy(batch, ensemble, weight):
        seen.append(weight)
        return with_bonus(batch, ensemble, weight)

    monkeypatch.setattr(methods, "with_bonus", spy)
    config = ft.FinetuneConfig(env="walker", teacher="mistake", steps=1500, seed_steps=500, unsup_steps=500,
                               interval=250, queries=10, feedback=20, segment_length=20, sac_hidden=(32, 32),
                               sac_batch=64, reward_hidden=32, reward_layers=2, reward_epochs=5, reset_updates=20,
                               eval_every=1500, eval_episodes=1, checkpoint_every=1500, agent_method="rune",
                               rune_beta0=0.05, rune_rho=1e-3)
    summary = ft.finetune(config, tmp_path / "rune")
    assert summary["done"] and summary["queries"] == 20
    # pre-training (steps 501..1000) uses the state entropy; every update after the first session gets the bonus
    assert len(seen) == 500
    assert seen == pytest.approx([0.05 * (1 - 1e-3) ** t for t in range(1001, 1501)])
