"""SAC: the squashed-Gaussian log-probability, determinism, and train-policy's resume and errors."""

import json
import math

import numpy as np
import pytest
import torch

from prefdata.cli import main
from prefdata.common.errors import PrefDataError
from prefdata.common.runfolder import RunFolder
from prefdata.policy import load_snapshot
from prefdata.rl.agent import SAC_PRESETS, SACAgent, SACConfig, sac_preset
from prefdata.rl.buffer import ReplayBuffer
from prefdata.rl.reference import ReferenceSAC
from prefdata.train_policy import TrainPolicyConfig, train

TINY = SACConfig(hidden=(16, 16), batch_size=16)


def filled_buffer(obs_dim=5, act_dim=2, n=200, seed=0):
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(n, obs_dim, act_dim)
    for _ in range(n):
        buf.add(rng.standard_normal(obs_dim), rng.uniform(-1, 1, act_dim), rng.standard_normal(),
                rng.standard_normal(obs_dim), False)
    return buf


def test_log_prob_matches_torch_distributions():
    agent = SACAgent(5, 3, TINY, seed=1)
    obs = torch.randn(64, 5)
    gen = torch.Generator().manual_seed(0)
    a, logp = agent.actor.sample(obs, gen)
    mean, log_std = agent.actor(obs)
    u = torch.atanh(a.clamp(-1 + 1e-6, 1 - 1e-6)).double()
    base = torch.distributions.Normal(mean.double(), log_std.exp().double())
    expected = (base.log_prob(u) - torch.log1p(-torch.tanh(u) ** 2)).sum(-1, keepdim=True)
    ok = a.abs().max(-1).values < 0.999  # away from the clamp
    torch.testing.assert_close(logp.double()[ok], expected[ok], rtol=1e-3, atol=1e-3)
    assert torch.all(log_std >= -5) and torch.all(log_std <= 2)


def test_same_seed_same_weights_and_updates_learn():
    buf = filled_buffer()
    weights = []
    for _ in range(2):
        agent = SACAgent(5, 2, TINY, seed=3)
        before = [p.clone() for p in agent.critic.parameters()]
        rng = np.random.default_rng(0)
        for _ in range(20):
            agent.update(buf.sample(16, rng))
        metrics = agent.metrics()
        assert set(metrics) >= {"critic_loss", "actor_loss", "alpha", "entropy"}
        assert all(math.isfinite(v) for v in metrics.values()) and agent.metrics() == {}
        assert any(not torch.equal(b, p) for b, p in zip(before, agent.critic.parameters()))
        weights.append(agent.actor_arrays())
    for k in weights[0]:
        np.testing.assert_array_equal(weights[0][k], weights[1][k])


def test_agent_leaves_the_global_torch_generator_alone():
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    agent = SACAgent(5, 2, TINY, seed=0)
    buf = filled_buffer()
    rng = np.random.default_rng(0)
    for _ in range(3):
        agent.update(buf.sample(16, rng))
    agent.reset_critic(seed=7)
    assert torch.equal(torch.rand(3), expected)


def test_stacked_critics_are_two_independent_q_networks():
    """Each slice of the stacked weights is one critic: the batched forward equals two plain MLPs."""
    agent = SACAgent(5, 2, TINY, seed=2)
    critic = agent.critic
    obs, act = torch.randn(7, 5), torch.rand(7, 2) * 2 - 1
    x = torch.cat([obs, act], -1)
    for k, q in enumerate(critic(obs, act)):
        h = x
        for i in range(critic.n_layers):
            h = h @ getattr(critic, f"weight{i}")[k] + getattr(critic, f"bias{i}")[k, 0]
            h = h.relu() if i < critic.n_layers - 1 else h
        torch.testing.assert_close(q, h)
    # Different draws for the two networks (independent initialisation).
    assert not torch.equal(critic.weight0[0], critic.weight0[1])


def test_update_matches_the_reference_sac_losses():
    """Three updates of the fast agent (hand-written gradients, fused Adam on stacked critics) equal
    SAC written plainly and differentiated by autograd (``prefdata.rl.reference``: two critics, mse
    sums, separate actor and temperature losses and optimisers), from the same weights, batches and
    noise."""
    agent = SACAgent(5, 2, TINY, seed=5)
    ref = ReferenceSAC(agent)
    buf, rng = filled_buffer(), np.random.default_rng(1)
    for _ in range(3):
        batch = buf.sample(16, rng)
        agent.update(batch)
        ref.update(batch)
        for fast, plain in ((agent.critic, ref.agent.critic), (agent.actor, ref.agent.actor),
                            (agent.critic_target, ref.agent.critic_target)):
            for a, b in zip(fast.parameters(), plain.parameters()):
                torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
        torch.testing.assert_close(agent.log_alpha, ref.agent.log_alpha)
    # The optimiser state is a plain Adam's: same moments as the reference's.
    for p_fast, p_ref in zip(agent.critic.parameters(), ref.agent.critic.parameters()):
        torch.testing.assert_close(agent.critic_opt.state[p_fast]["exp_avg"], ref.critic_opt.state[p_ref]["exp_avg"],
                                   rtol=1e-4, atol=1e-7)
        assert int(agent.critic_opt.state[p_fast]["step"]) == 3


@pytest.mark.slow
def test_the_compiled_update_computes_what_the_reference_does():
    """``compile=True`` (the two gradient functions as inductor graphs, its kernels fused differently,
    so not bit-identical) stays on the autograd reference through three updates, as the eager agent
    does; and it is deterministic: two compiled agents from one seed end with the same bits."""
    agents = [SACAgent(5, 2, TINY, seed=5, compile=True) for _ in range(2)]
    ref = ReferenceSAC(agents[0])
    buf, rng = filled_buffer(), np.random.default_rng(1)
    for _ in range(3):
        batch = buf.sample(16, rng)
        for agent in agents:
            agent.update(batch)
        ref.update(batch)
        for fast, plain in ((agents[0].critic, ref.agent.critic), (agents[0].actor, ref.agent.actor)):
            for a, b in zip(fast.parameters(), plain.parameters()):
                torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
    for a, b in zip(agents[0].actor.parameters(), agents[1].actor.parameters()):
        assert torch.equal(a, b)


def test_numpy_policy_matches_the_torch_actor(tmp_path):
    from prefdata.policy import NumpyPolicy

    agent = SACAgent(5, 2, TINY, seed=4)
    a = agent.actor_arrays()
    policy = NumpyPolicy("p", [(a["w0"], a["b0"]), (a["w1"], a["b1"]), (a["w2"], a["b2"])], 5, 2)
    obs = np.random.default_rng(0).standard_normal((10, 5)).astype(np.float32)
    np.testing.assert_allclose(policy.act(obs), agent.act(obs, deterministic=True), rtol=1e-5, atol=1e-6)


def test_presets_hold_the_papers_settings():
    dmc, mw = SAC_PRESETS["paper-dmc"], SAC_PRESETS["paper-metaworld"]
    assert dmc.hidden == (1024, 1024) and dmc.batch_size == 1024 and dmc.actor_lr == 5e-4
    assert SAC_PRESETS["paper-quadruped"].actor_lr == 1e-4
    assert mw.hidden == (256, 256, 256) and mw.batch_size == 512 and mw.actor_lr == 3e-4
    assert math.isclose(dmc.init_temperature, 0.1) and dmc.target_update_every == 2 and dmc.tau == 0.005
    with pytest.raises(PrefDataError, match="unknown SAC preset"):
        sac_preset("huge")


def tiny_run(out, **kw):
    args = dict(env="cheetah", steps=3000, out=str(out), seed=5, sac=TINY, random_steps=1000, n_snapshots=3,
                eval_episodes=1, checkpoint_every=100_000)
    args.update(kw)
    return TrainPolicyConfig(**args)


@pytest.mark.slow
def test_killed_and_resumed_run_equals_the_uninterrupted_one(tmp_path):
    short = dict(steps=2000, random_steps=900, n_snapshots=2)  # 100 updates before the pause, 1000 after
    train(tiny_run(tmp_path / "a", **short))
    train(tiny_run(tmp_path / "b", pause_after=1000, **short))
    assert not (tmp_path / "b" / "snapshots" / "cheetah-step2000.safetensors").exists()
    train(tiny_run(tmp_path / "b", **short))
    a = json.loads((tmp_path / "a" / "snapshots.json").read_text())
    b = json.loads((tmp_path / "b" / "snapshots.json").read_text())
    assert [s["train_step"] for s in a] == [0, 2000]
    assert a == b
    pa = load_snapshot(tmp_path / "a" / "snapshots" / "cheetah-step2000.safetensors")
    pb = load_snapshot(tmp_path / "b" / "snapshots" / "cheetah-step2000.safetensors")
    for (wa, ba), (wb, bb) in zip(pa.weights, pb.weights):
        np.testing.assert_array_equal(wa, wb)
        np.testing.assert_array_equal(ba, bb)
    first = load_snapshot(tmp_path / "a" / "snapshots" / "cheetah-step0.safetensors")
    assert not np.array_equal(first.weights[0][0], pa.weights[0][0])
    log = (tmp_path / "b" / "train.log").read_text()
    assert "resumed at step 1000" in log and log.count("snapshot step 0:") == 1


@pytest.mark.slow
def test_warm_start_continues_the_agent_with_an_empty_buffer(tmp_path):
    """Only agent.safetensors survived (the buffer stayed on another machine): --warm-start goes on
    from the agent, refills the buffer with the policy, and says so; without it the run is refused."""
    short = dict(steps=2000, random_steps=900, n_snapshots=2)
    train(tiny_run(tmp_path / "w", pause_after=1000, **short))
    agent_file = tmp_path / "w" / "agent.safetensors"
    assert agent_file.stat().st_size < (tmp_path / "w" / "checkpoint.safetensors").stat().st_size
    (tmp_path / "w" / "checkpoint.safetensors").unlink()
    with pytest.raises(PrefDataError, match="resume with --resume alone"):
        (tmp_path / "w" / "checkpoint.safetensors").write_bytes(agent_file.read_bytes())  # a readable one
        train(tiny_run(tmp_path / "w", **short), warm_start=True)
    (tmp_path / "w" / "checkpoint.safetensors").unlink()
    train(tiny_run(tmp_path / "w", **short), warm_start=True)
    log = (tmp_path / "w" / "train.log").read_text()
    assert "warm start at step 1000" in log and "resumed" not in log
    summary = json.loads((tmp_path / "w" / "summary.json").read_text())
    assert summary["warm_starts"] == [1000] and summary["steps"] == 2000
    assert [s["train_step"] for s in json.loads((tmp_path / "w" / "snapshots.json").read_text())] == [0, 2000]
    code = main(["train-policy", "--env", "cheetah", "--steps", "10", "--out", str(tmp_path / "z"), "--warm-start"])
    assert code == 2


@pytest.mark.slow
def test_a_checkpoint_of_another_network_is_named_not_loaded(tmp_path):
    short = dict(steps=2000, random_steps=900, n_snapshots=2, pause_after=1000)
    train(tiny_run(tmp_path / "small", **short))
    train(tiny_run(tmp_path / "wide", sac=SACConfig(hidden=(24, 24), batch_size=16), **short))
    (tmp_path / "wide" / "checkpoint.safetensors").write_bytes((tmp_path / "small" / "checkpoint.safetensors").read_bytes())
    with pytest.raises(PrefDataError, match="has shape"):
        train(tiny_run(tmp_path / "wide", sac=SACConfig(hidden=(24, 24), batch_size=16), steps=2000, random_steps=900,
                       n_snapshots=2))


def test_broken_checkpoint_is_a_clear_error(tmp_path, capsys):
    run = tmp_path / "run"
    RunFolder(run, "train-policy", ["checkpoint.safetensors"]).create("unfinished")
    (run / "checkpoint.safetensors").write_bytes(b"not a checkpoint")
    with pytest.raises(PrefDataError, match="checkpoint.safetensors: damaged checkpoint"):
        train(tiny_run(run))
    (run / "config.json").unlink(missing_ok=True)  # the command line below runs other settings than tiny_run
    code = main(["train-policy", "--env", "cheetah", "--steps", "10", "--out", str(run)])
    assert code == 2
    err = capsys.readouterr().err
    assert "damaged checkpoint" in err and "Traceback" not in err


def test_a_folder_the_project_did_not_make_is_refused(tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    with pytest.raises(PrefDataError, match="not a run folder of train-policy"):
        train(tiny_run(tmp_path / "mine"))
    assert [p.name for p in (tmp_path / "mine").iterdir()] == ["notes.txt"]


def test_resume_with_another_configuration_is_refused(tmp_path):
    train(tiny_run(tmp_path / "r", steps=1000, n_snapshots=1, random_steps=1000))
    with pytest.raises(PrefDataError, match="another configuration"):
        train(tiny_run(tmp_path / "r", steps=1000, n_snapshots=1, seed=6))


def test_unknown_env_from_the_cli(tmp_path, capsys):
    assert main(["train-policy", "--env", "hopper", "--steps", "10", "--out", str(tmp_path / "x")]) == 2
    assert "unknown env 'hopper'" in capsys.readouterr().err


def test_a_run_killed_before_its_config_starts_afresh_on_resume(tmp_path):
    """A kill (or a full disk) between the run folder's marker and its config leaves a folder with
    nothing of the run in it: --resume starts it, as the same command without --resume would."""
    run = tmp_path / "run"
    RunFolder(run, "train-policy", ["checkpoint.safetensors", "config.json"]).create("unfinished")
    code = main(["train-policy", "--env", "cheetah", "--steps", "10", "--out", str(run), "--resume",
                 "--eval-episodes", "1", "--snapshots", "1"])
    assert code == 0 and (run / "summary.json").exists() and not (run / "INCOMPLETE").exists()
