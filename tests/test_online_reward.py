"""The agent's reward online: pessimism (mean - k * std), standardisation, pool replay at a set
ratio, and a minimum of gradient steps per feedback session."""

import dataclasses
import subprocess

import numpy as np
import pytest
import torch

from reward_learning.online.finetune import Finetune, FinetuneConfig

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def reward_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("online-reward")
    for cmd in (["prefdata", "generate", "--env", "walker", "--n", "40", "--teacher", "oracle", "--episodes", "2",
                 "--heldout", "1", "--segment-length", "20", "--out", "w.h5"],
                ["reward-train", "w.h5", "--out", "rm", "--hidden", "16", "--layers", "1", "--epochs", "2"]):
        r = subprocess.run(cmd, cwd=d, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    return d / "rm"


def config(reward_run, **kw):
    base = dict(env="walker", reward=str(reward_run), steps=1000, seed_steps=200, interval=400, queries=5,
                feedback=10, segment_length=20, sac_hidden=(16, 16), sac_batch=64, eval_every=1000,
                eval_episodes=1, reward_epochs=2)
    return FinetuneConfig(**{**base, **kw})


def fill(run, n=300, seed=0):
    rng = np.random.default_rng(seed)
    run.buffer.start_episode(0)
    for _ in range(n):
        o, a = rng.standard_normal(24).astype(np.float32), rng.uniform(-1, 1, 6).astype(np.float32)
        run.buffer.add(o, a, 0.0, 0.0, False, o)


def test_pessimism_zero_is_the_ensemble_mean_and_k_subtracts_the_members_std(reward_run, tmp_path):
    plain = Finetune(config(reward_run), tmp_path / "a", progress=False)
    fill(plain)
    obs, act = plain.buffer.obs[:50], plain.buffer.transitions.act[:50]  # the first 50 of 300 filled
    np.testing.assert_array_equal(plain.agent_reward(obs, act), plain.learned.predict(obs, act))
    careful = Finetune(config(reward_run, pessimism=2.0), tmp_path / "b", progress=False)
    members = careful.learned.model.predict_members(obs, act)
    np.testing.assert_allclose(careful.agent_reward(obs, act), members.mean(0) - 2.0 * members.std(0), rtol=1e-6)
    assert np.all(careful.agent_reward(obs, act) <= plain.agent_reward(obs, act) + 1e-6)
    # one step's reward (the per-step path) agrees with the batched one
    careful.reward_stats = (0.0, 1.0)
    assert careful.step_reward(obs[0], act[0]) == pytest.approx(float(careful.agent_reward(obs[:1], act[:1])[0]),
                                                                abs=1e-5)


def test_relabelling_standardises_buffer_and_pool_with_one_set_of_stats(reward_run, tmp_path):
    run = Finetune(config(reward_run, pool_ratio=0.25), tmp_path / "s", progress=False)
    fill(run)
    run.relabel()
    both = np.concatenate([run.buffer.transitions.reward[:run.buffer.size], run.pool.reward[:run.pool.size]])
    assert abs(both.mean()) < 1e-4 and abs(both.std() - 1) < 1e-3
    mean, std = run.reward_stats
    o, a = run.buffer.obs[7], run.buffer.transitions.act[7]
    assert run.step_reward(o, a) == pytest.approx((run.learned.step_reward(o, a) - mean) / std, abs=1e-5)
    assert run.buffer.transitions.reward[7] == pytest.approx(run.step_reward(o, a), abs=1e-4)


def test_the_pool_sampling_ratio_is_respected(reward_run, tmp_path):
    run = Finetune(config(reward_run, pool_ratio=0.25), tmp_path / "p", progress=False)
    fill(run)
    pool_rows = {r.tobytes() for r in run.pool.obs[:run.pool.size]}
    own_rows = {r.tobytes() for r in run.buffer.obs}
    for _ in range(5):
        batch = run.sample_batch()
        assert batch.obs.shape[0] == 64
        rows = [r.tobytes() for r in batch.obs.numpy()]
        assert all(r in own_rows for r in rows[:48]) and all(r in pool_rows for r in rows[48:])
        assert batch.reward.shape == (64, 1) and torch.all(batch.not_done == 1)
    assert Finetune(config(reward_run), tmp_path / "q", progress=False).sample_batch.__self__.pool is None


def test_pool_replay_needs_a_reward_run():
    from prefdata.common.errors import PrefDataError

    with pytest.raises(PrefDataError, match="pool_ratio needs a reward run"):
        FinetuneConfig(env="walker", pool_ratio=0.5)


def test_every_session_trains_at_least_the_minimum_steps(reward_run, tmp_path):
    """With an early stop that fires after the first epoch, an update takes one step; with
    reward_min_steps 30 it takes at least 30 (within the schedule's budget of 50)."""
    steps = {}
    for k in (0, 30):
        run = Finetune(config(reward_run, reward_min_steps=k, offline_labels="drop"), tmp_path / f"m{k}", progress=False)
        fill(run)
        run.learned.config = dataclasses.replace(run.learned.config, epochs=50, early_stop_acc=0.0)
        rng = np.random.default_rng(0)
        start = rng.integers(0, 250, size=(20, 2))
        label = np.eye(2, dtype=np.float32)[rng.integers(0, 2, 20)]
        act = run.buffer.transitions.act[:run.buffer.size]
        steps[k] = run.learned.update(run.buffer.obs, act, start, label, 20)["steps"]
    assert steps[0] == 1 and 30 <= steps[30] <= 50


def test_pool_queries_pair_agent_segments_with_pool_segments_by_true_return(reward_run, tmp_path):
    """queries 5, pool_queries 0.4: 2 of each session's queries pit an agent segment against a pool
    segment, 3 stay agent against agent; the oracle labels a mixed pair by the two true returns, and
    the reward update trains on both kinds (the pool's steps laid after the buffer's)."""
    (tmp_path / "pq").mkdir()  # the run's log goes there (run() makes it)
    run = Finetune(config(reward_run, pool_queries=0.4, teacher="oracle", offline_labels="drop"), tmp_path / "pq",
                   progress=False)
    rng = np.random.default_rng(1)
    run.buffer.start_episode(0)
    for _ in range(300):
        o, a = rng.standard_normal(24).astype(np.float32), rng.uniform(-1, 1, 6).astype(np.float32)
        run.buffer.add(o, a, 0.0, float(rng.uniform(0, 1)), False, o)
    run.session(running_return=100.0, running_steps=300)
    assert run.store.n_queries == 3 and run.pool_pairs.asked == 2 and len(run.pool_pairs) == 2
    assert run.queries_used == 5 and run.store.sessions[-1]["n_pool_queries"] == 2
    obs, act, start, label = run._training_pairs()
    n_buffer = run.buffer.size
    assert len(obs) == n_buffer + len(run.query_pool.obs) and len(start) == len(run.store) + 2
    pool_rows = start[len(run.store):]
    assert np.all(pool_rows[:, 0] < n_buffer) and np.all(pool_rows[:, 1] >= n_buffer)
    true = np.concatenate([run.buffer.true_reward[:n_buffer], run.query_pool.reward])
    returns = true[pool_rows[:, :, None] + np.arange(20)].sum(-1)  # (2, 2): agent, pool
    np.testing.assert_array_equal(label[len(run.store):].argmax(1), returns.argmax(1))
    np.testing.assert_array_equal(obs[pool_rows[:, 1]], run.query_pool.obs[run.pool_pairs.arrays["pool_step"]])


def test_pool_queries_zero_leaves_the_session_as_it_was(reward_run, tmp_path):
    runs = []
    for kw in ({}, {"pool_queries": 0.0}):
        (tmp_path / f"z{len(runs)}").mkdir()
        run = Finetune(config(reward_run, teacher="oracle", offline_labels="drop", **kw), tmp_path / f"z{len(runs)}",
                       progress=False)
        fill(run)
        run.session(running_return=10.0, running_steps=300)
        runs.append(run)
    a, b = (r.store.state() for r in runs)
    assert all(np.array_equal(a[k], b[k]) for k in a) and len(runs[1].pool_pairs) == 0


def test_pool_queries_need_a_reward_run():
    from prefdata.common.errors import PrefDataError

    with pytest.raises(PrefDataError, match="pool_queries needs a reward run"):
        FinetuneConfig(env="walker", pool_queries=0.5)
