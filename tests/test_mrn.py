"""MRN: the inner step is Adam's, the outer step moves the reward model and nothing of the agent."""

import copy
import math

import pytest
import torch

from prefdata.rl.agent import SACAgent, SACConfig
from prefdata.rl.buffer import Batch
from reward_learning.model import RewardEnsemble
from reward_learning.online.mrn import adam_step, meta_every, meta_update, outer_loss

OBS, ACT = 4, 2


def _batch(seed, n=32):
    g = torch.Generator().manual_seed(seed)
    return Batch(torch.randn(n, OBS, generator=g), torch.rand(n, ACT, generator=g) * 2 - 1,
                 torch.randn(n, 1, generator=g), torch.randn(n, OBS, generator=g), torch.ones(n, 1))


def _agent():
    agent = SACAgent(OBS, ACT, SACConfig(hidden=(16, 16), batch_size=32), seed=0)
    for k in range(3):  # optimisers with moments, a generator that has moved, targets updated
        agent.update(_batch(k))
    return agent


def _ensemble():
    model = RewardEnsemble(OBS + ACT, hidden=16, layers=2, members=3)
    model.reset_parameters(torch.Generator().manual_seed(0))
    return model


def _pairs(n=8):
    g = torch.Generator().manual_seed(5)
    label = torch.tensor([[0.0, 1.0], [1.0, 0.0], [0.5, 0.5], [0.0, 1.0]] * (n // 4))
    return torch.randn(n, 2, OBS, generator=g), torch.rand(n, 2, ACT, generator=g) * 2 - 1, label


def _flat(state):
    """Every tensor and number of a nested state dict, with its path."""
    if isinstance(state, dict):
        return {f"{k}/{p}": v for k, sub in state.items() for p, v in _flat(sub).items()}
    if isinstance(state, (list, tuple)):
        return {f"{i}/{p}": v for i, sub in enumerate(state) for p, v in _flat(sub).items()}
    return {"": state}


def _same(a, b):
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b)
    return a == b


def test_meta_steps_follow_table_5():
    assert [meta_every(e) for e in ("walker", "quadruped", "door-open", "sweep-into", "cheetah", "window-open")] \
        == [1000, 3000, 10000, 10000, 5000, 5000]


@pytest.mark.parametrize("warm", [False, True])
def test_inner_step_is_the_optimisers_adam_step(warm):
    torch.manual_seed(0)
    net = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    x = torch.randn(10, 3)
    if warm:
        for _ in range(4):
            opt.zero_grad()
            net(x).pow(2).sum().backward()
            opt.step()
    params = dict(net.named_parameters())
    grads = torch.autograd.grad(net(x).pow(3).sum(), tuple(params.values()))
    state_before = _flat(copy.deepcopy(opt.state_dict()))
    predicted = adam_step(params, grads, opt)
    state_after = _flat(opt.state_dict())
    assert state_after.keys() == state_before.keys()
    assert all(_same(v, state_after[k]) for k, v in state_before.items())  # the state is only read
    with torch.no_grad():
        saved = {k: p.clone() for k, p in params.items()}
    for p, g in zip(params.values(), grads):
        p.grad = g.clone()
    opt.step()
    for k, p in params.items():
        assert torch.allclose(predicted[k], p, atol=1e-6), k
        assert not torch.equal(p, saved[k])


def test_outer_step_changes_the_reward_model_and_nothing_else():
    agent, model = _agent(), _ensemble()
    agent_before = {k: (v.clone() if isinstance(v, torch.Tensor) else copy.deepcopy(v))
                    for k, v in _flat(agent.state_dict()).items()}
    agent_params = [*agent.critic.parameters(), *agent.actor.parameters(), agent.log_alpha]
    grads_before = [None if p.grad is None else p.grad.clone() for p in agent_params]
    reward_before = [p.detach().clone() for p in model.parameters()]
    opt = torch.optim.Adam(model.parameters(), lr=3e-4)
    first_obs, first_act, label = _pairs()
    loss = meta_update(agent, model, opt, _batch(10), first_obs, first_act, label, torch.Generator().manual_seed(3))
    assert loss > 0
    changed = [not torch.equal(a, p) for a, p in zip(reward_before, model.parameters())]
    assert all(changed)  # every layer of every member moved
    agent_after = _flat(agent.state_dict())
    assert agent_after.keys() == agent_before.keys()
    for k, v in agent_before.items():
        assert _same(v, agent_after[k]), k
    for p, g in zip(agent_params, grads_before):  # no gradient was accumulated into the agent either
        assert (p.grad is None and g is None) or torch.equal(p.grad, g)


def test_outer_gradient_flows_through_the_inner_step():
    """The outer loss depends on the reward only through the updated critic: a reward model that
    prefers the labelled-better side changes the loss, and its gradient is finite and non-zero."""
    agent, model = _agent(), _ensemble()
    first_obs, first_act, label = _pairs()
    loss = outer_loss(agent, model, _batch(10), first_obs, first_act, label, torch.Generator().manual_seed(3))
    grads = torch.autograd.grad(loss, tuple(model.parameters()))
    assert all(torch.isfinite(g).all() for g in grads)
    assert sum(float(g.abs().sum()) for g in grads) > 0


@pytest.mark.slow
def test_a_short_online_run_takes_meta_steps_on_schedule(tmp_path):
    from reward_learning.online.finetune import FinetuneConfig, finetune

    config = FinetuneConfig(env="walker", teacher="mistake", steps=1500, seed_steps=500, unsup_steps=500,
                            interval=250, queries=10, feedback=40, segment_length=20, sac_hidden=(32, 32),
                            sac_batch=64, reward_hidden=32, reward_layers=2, reward_epochs=5, reset_updates=20,
                            eval_every=1500, eval_episodes=1, checkpoint_every=1500, agent_method="mrn", meta_every=100)
    summary = finetune(config, tmp_path / "mrn")
    assert summary["done"] and summary["queries"] == 20
    log = (tmp_path / "mrn" / "log.txt").read_text().splitlines()
    steps = [int(line.split(" step ")[1].split(":")[0]) for line in log if "MRN meta-step" in line]
    assert steps == [1100, 1200, 1300, 1400, 1500]  # after the first session (1000), every 100 steps
    losses = [float(line.rsplit(" ", 1)[1]) for line in log if "MRN meta-step" in line]
    assert all(math.isfinite(x) and x > 0 for x in losses)


def test_bad_online_method_settings_are_refused():
    from prefdata.common.errors import PrefDataError
    from reward_learning.online.finetune import FinetuneConfig

    with pytest.raises(PrefDataError, match="agent_method must be one of pebble, rune, mrn"):
        FinetuneConfig(agent_method="bogus")
    with pytest.raises(PrefDataError, match="baseline sac"):
        FinetuneConfig(agent_method="rune", baseline="sac")
    with pytest.raises(PrefDataError, match="meta_every"):
        FinetuneConfig(agent_method="mrn", meta_every=0)
