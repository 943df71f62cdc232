"""A learned reward inside other RL libraries (reward_learning.wrappers): the tasks as gymnasium
environments that give the pools' episodes, the reward replaced by a run's prediction, and
Stable-Baselines3's SAC trained for a few hundred steps on it."""

import subprocess

import numpy as np
import pytest

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("wrap")
    for cmd in (["prefdata", "generate", "--env", "walker", "--n", "20", "--episodes", "2", "--heldout", "1",
                 "--out", "w.h5"],
                ["reward-train", "w.h5", "--out", "rm", "--hidden", "16", "--layers", "1", "--epochs", "2"]):
        r = subprocess.run(cmd, cwd=d, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    import reward_learning

    return reward_learning.load(d / "rm")


def test_task_env_gives_the_pools_episodes_and_passes_gymnasiums_checker():
    from gymnasium.utils.env_checker import check_env

    from prefdata.envs import make_env
    from reward_learning.wrappers import TaskEnv

    env = TaskEnv("walker")
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=7)
    task = make_env("walker")
    assert np.array_equal(obs, task.reset(7)) and info["episode_seed"] == 7
    a = np.full(6, 0.3, np.float32)
    o1, r1, term, trunc, _ = env.step(a)
    o2, r2, _ = task.step(a)
    assert np.array_equal(o1, o2) and r1 == r2 and not term and not trunc
    steps, truncated = 1, False
    while not truncated:
        truncated = env.step(a)[3]
        steps += 1
    assert steps == 1000  # truncated exactly at the time limit


def test_learned_reward_replaces_the_reward_with_the_runs_prediction(run):
    from reward_learning.wrappers import LearnedReward, TaskEnv

    env = LearnedReward(TaskEnv("walker"), run)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.uniform(-1.5, 1.5, 6).astype(np.float32)  # outside the box: the executed (clipped) action counts
        nxt, reward, _, _, info = env.step(a)
        assert reward == pytest.approx(float(run.predict(obs[None], np.clip(a, -1, 1)[None])[0]), abs=1e-7)
        assert "true_reward" in info and info["true_reward"] != reward
        obs = nxt


def test_stable_baselines3_sac_trains_on_the_learned_reward(run):
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv

    from reward_learning.wrappers import TaskEnv, VecLearnedReward

    venv = VecLearnedReward(DummyVecEnv([lambda: TaskEnv("walker")]), run)
    agent = SAC("MlpPolicy", venv, learning_starts=100, batch_size=32, policy_kwargs={"net_arch": [32, 32]}, seed=0,
                device="cpu")
    agent.learn(total_timesteps=300)
    buffer = agent.replay_buffer
    n = buffer.pos
    assert n == 300
    obs, act, rew = buffer.observations[:n, 0], buffer.actions[:n, 0], buffer.rewards[:n, 0]
    np.testing.assert_allclose(rew, run.predict(obs, act), atol=1e-6)
