"""IQL: the hand-written update equals IQL written plainly with autograd; a zero reward makes the
actor's update behaviour cloning."""

import copy

import numpy as np
import pytest
import torch

from prefdata.rl.buffer import ReplayBuffer
from prefdata.rl.iql import IQLAgent, IQLConfig
from prefdata.rl.reference import ReferenceIQL

TINY = IQLConfig(hidden=(16, 16), batch_size=32, total_steps=10)


def buffer(n=300, obs_dim=5, act_dim=2, seed=0, reward=True):
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(n, obs_dim, act_dim)
    for _ in range(n):
        buf.add(rng.standard_normal(obs_dim), rng.uniform(-1, 1, act_dim), rng.standard_normal() if reward else 0.0,
                rng.standard_normal(obs_dim), False)
    return buf


def test_update_matches_iql_written_with_autograd():
    """IQL as the reference implementations write it (``prefdata.rl.reference``), from the same
    weights and batches."""
    agent = IQLAgent(5, 2, TINY, seed=3)
    ref = ReferenceIQL(agent)
    buf, rng = buffer(), np.random.default_rng(1)
    for _ in range(4):
        batch = buf.sample(32, rng)
        agent.update(batch)
        ref.update(batch)
        for fast, plain in ((agent.actor, ref.agent.actor), (agent.critic, ref.agent.critic), (agent.value, ref.agent.value),
                            (agent.critic_target, ref.agent.critic_target)):
            for a, b in zip(fast.parameters(), plain.parameters()):
                torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
        torch.testing.assert_close(agent.log_std, ref.agent.log_std, rtol=1e-4, atol=1e-6)
    assert set(agent.metrics()) == {"q_loss", "v_loss", "actor_loss", "mean_weight", "mean_advantage"}


@pytest.mark.slow
def test_the_compiled_update_computes_what_the_reference_does():
    """``compile=True`` (not the eager bits) stays on the autograd reference and is deterministic."""
    agents = [IQLAgent(5, 2, TINY, seed=3, compile=True) for _ in range(2)]
    ref = ReferenceIQL(agents[0])
    buf, rng = buffer(), np.random.default_rng(1)
    for _ in range(4):
        batch = buf.sample(32, rng)
        for agent in agents:
            agent.update(batch)
        ref.update(batch)
        for fast, plain in ((agents[0].actor, ref.agent.actor), (agents[0].critic, ref.agent.critic),
                            (agents[0].value, ref.agent.value)):
            for a, b in zip(fast.parameters(), plain.parameters()):
                torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
    for a, b in zip(agents[0].actor.parameters(), agents[1].actor.parameters()):
        assert torch.equal(a, b)


def test_zero_reward_makes_the_actor_update_behaviour_cloning():
    """Q and V start at zero (last layers zeroed); with zero rewards they stay exactly zero, every
    advantage weight is exactly 1, and the actor follows plain behaviour cloning step for step."""
    agent = IQLAgent(5, 2, TINY, seed=4)
    with torch.no_grad():
        for net in (agent.critic, agent.critic_target, agent.value):
            last = net.n_layers - 1
            getattr(net, f"weight{last}").zero_()
            getattr(net, f"bias{last}").zero_()
    bc_actor, bc_log_std = copy.deepcopy(agent.actor), agent.log_std.detach().clone().requires_grad_(True)
    bc_opt = torch.optim.Adam([*bc_actor.parameters(), bc_log_std], lr=TINY.lr)
    buf, rng = buffer(reward=False), np.random.default_rng(2)
    for step in range(5):
        batch = buf.sample(32, rng)
        agent.update(batch)
        mean = torch.tanh(bc_actor(batch.obs))
        for group in bc_opt.param_groups:
            group["lr"] = agent.actor_lr(step)
        bc_opt.zero_grad()
        (-torch.distributions.Normal(mean, bc_log_std.exp()).log_prob(batch.act).sum(-1).mean()).backward()
        bc_opt.step()
    m = agent.metrics()
    assert m["mean_weight"] == 1.0 and m["mean_advantage"] == 0.0 and m["q_loss"] == 0.0
    for a, b in zip(agent.actor.parameters(), bc_actor.parameters()):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_at_temperature_zero_only_the_actor_trains_and_it_is_the_full_updates_actor_bit_for_bit():
    """Every weight is exp(0 * A) = 1 whatever the critics say, so the update skips them: the actor and
    log-std equal those of the full update (forced) exactly, and the critics stay at their initialisation."""
    config = IQLConfig(hidden=(16, 16), batch_size=32, total_steps=10, temperature=0.0)
    cloning, full = IQLAgent(5, 2, config, seed=5), IQLAgent(5, 2, config, seed=5)
    assert cloning.cloning
    full.cloning = False
    critic_before = copy.deepcopy(cloning.critic.state_dict())
    buf, rng = buffer(), np.random.default_rng(3)
    for _ in range(6):
        batch = buf.sample(32, rng)
        cloning.update(batch)
        full.update(batch)
    for a, b in zip(cloning.actor.parameters(), full.actor.parameters()):
        assert torch.equal(a, b)
    assert torch.equal(cloning.log_std, full.log_std)
    assert all(torch.equal(v, critic_before[k]) for k, v in cloning.critic.state_dict().items())
    assert not all(torch.equal(v, critic_before[k]) for k, v in full.critic.state_dict().items())
    m, f = cloning.metrics(), full.metrics()
    assert m["mean_weight"] == f["mean_weight"] == 1.0 and m["actor_loss"] == f["actor_loss"]
    assert np.isnan(m["q_loss"]) and np.isnan(m["v_loss"]) and not np.isnan(f["q_loss"])
    assert not IQLAgent(5, 2, TINY, seed=5).cloning and not IQLAgent(5, 2, config, seed=5, train_critics=True).cloning


def test_snapshot_arrays_act_like_the_actor():
    from prefdata.policy import NumpyPolicy

    agent = IQLAgent(5, 2, TINY, seed=1)
    a = agent.actor_arrays()
    policy = NumpyPolicy("iql", [(a[f"w{i}"], a[f"b{i}"]) for i in range(3)], 5, 2)
    obs = np.random.default_rng(0).standard_normal((8, 5)).astype(np.float32)
    np.testing.assert_allclose(policy.act(obs), agent.act(obs), rtol=1e-5, atol=1e-6)


def test_standardised_observations_fold_into_the_saved_actor():
    """--normalize-obs: the pool's observations standardised in place, and the actor saved for raw
    observations acts as the trained actor does on standardised ones."""
    from eval.policy import fold_standardisation, standardise_obs
    from prefdata.policy import NumpyPolicy

    buf = buffer()
    raw = buf.obs[:buf.size].copy() * 7.0 + 3.0
    buf.obs[:buf.size] = raw
    mean, std = standardise_obs(buf)
    assert np.allclose(buf.obs[:buf.size].mean(0), 0, atol=1e-5) and np.allclose(buf.obs[:buf.size].std(0), 1, atol=1e-3)
    agent = IQLAgent(5, 2, TINY, seed=3)
    for _ in range(3):
        agent.update(buf.sample(32, np.random.default_rng(0)))
    policy = NumpyPolicy.from_arrays("p", fold_standardisation(agent.actor_arrays(), mean, std), 5, 2)
    expected = agent.act(((raw[:20] - mean) / std).astype(np.float32))
    assert np.allclose([policy.act(o) for o in raw[:20]], expected, atol=1e-5)


def test_normalize_obs_is_in_the_identity_only_when_on():
    from eval.policy import PolicyCheckConfig, policy_settings

    assert "normalize_obs" not in PolicyCheckConfig(dataset="d.h5", reward="true").identity()
    assert PolicyCheckConfig(dataset="d.h5", reward="true", normalize_obs=True).identity()["normalize_obs"] is True
    assert "normalize_obs" not in policy_settings({})
    assert policy_settings({"normalize_obs": True})["normalize_obs"] is True


def test_an_offline_agent_becomes_a_sac_agent_that_acts_and_values_as_iql_did(tmp_path):
    """--init-policy's conversion: IQL trained on standardised observations, saved on raw ones
    (``offline_agent_state``), loaded by SAC (``start_from_offline``): the same deterministic
    actions, IQL's log-std as SAC's, the critics' values on raw observations those IQL's critics give
    on standardised ones; a damaged or foreign file is one error naming it."""
    from eval.policy import standardise_obs
    from prefdata.common.checkpoint import save_state
    from prefdata.common.errors import PrefDataError
    from prefdata.policy import NumpyPolicy
    from prefdata.rl.agent import SACAgent, SACConfig
    from prefdata.rl.iql import load_offline_agent, offline_agent_state

    buf = buffer()
    raw = buf.obs[:buf.size].copy() * 7.0 + 3.0
    buf.obs[:buf.size] = raw
    stats = standardise_obs(buf)
    agent = IQLAgent(5, 2, TINY, seed=3)
    for _ in range(5):
        agent.update(buf.sample(32, np.random.default_rng(0)))
    with torch.no_grad():
        agent.log_std.copy_(torch.tensor([-1.3, -0.4]))
    path = save_state(tmp_path / "agent.safetensors", offline_agent_state(agent, stats, {"env": "x"}))
    offline = load_offline_agent(path)
    sac = SACAgent(5, 2, SACConfig(hidden=(16, 16), batch_size=32), seed=0)
    sac.start_from_offline(offline)

    x = raw[:20].astype(np.float32)
    z = ((raw[:20] - stats[0]) / stats[1]).astype(np.float32)
    np.testing.assert_allclose(sac.act(x, deterministic=True), agent.act(z), atol=1e-5)
    policy = NumpyPolicy.from_arrays("p", sac.actor_arrays(), 5, 2)  # the evaluator fine-tuning uses
    np.testing.assert_allclose(np.stack([policy.act(o) for o in x]), agent.act(z), atol=1e-5)
    with torch.no_grad():
        _, log_std = sac.actor(torch.from_numpy(x))
    np.testing.assert_allclose(log_std.numpy(), np.broadcast_to([-1.3, -0.4], (20, 2)), atol=1e-5)
    a = torch.from_numpy(np.random.default_rng(1).uniform(-1, 1, (20, 2)).astype(np.float32))
    with torch.no_grad():
        ours = sac.critic.q_values(torch.from_numpy(x), a)
        theirs = agent.critic.stacked(torch.cat([torch.from_numpy(z), a], -1))
        np.testing.assert_allclose(ours.numpy(), theirs.numpy(), rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(sac.critic_target.q_values(torch.from_numpy(x), a).numpy(),
                                   agent.critic_target.stacked(torch.cat([torch.from_numpy(z), a], -1)).numpy(),
                                   rtol=1e-4, atol=1e-4)

    with pytest.raises(PrefDataError, match="networks are \\[16, 16\\] wide"):
        SACAgent(5, 2, SACConfig(hidden=(32, 32)), seed=0).start_from_offline(offline)
    save_state(tmp_path / "other.safetensors", {"format": "something else"})
    with pytest.raises(PrefDataError, match="not an IQL agent"):
        load_offline_agent(tmp_path / "other.safetensors")
    broken = offline_agent_state(agent, stats, {})
    broken["actor"]["w0"] = broken["actor"]["w0"][:, :3]
    save_state(tmp_path / "broken.safetensors", broken)
    with pytest.raises(PrefDataError, match="layer 0 does not map 5"):
        load_offline_agent(tmp_path / "broken.safetensors")
