"""Unit tests of the PEBBLE pieces that need no simulator: k-NN entropy, running std, the online
buffer's relabelling, query selection and the teacher's adaptive thresholds."""

import numpy as np
import pytest
import torch

from prefdata.common.errors import PrefDataError
from prefdata.episodes import EpisodeSet
from prefdata.teachers import Annotator, parse_teacher
from reward_learning.online.entropy import RunningMeanStd, StateEntropyReward, knn_distance
from reward_learning.online.feedback import run_session, select_queries
from reward_learning.online.labels import LabelStore
from reward_learning.online.replay import OnlineBuffer


def test_knn_distance_on_points_of_a_line():
    ref = torch.tensor([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [7.0, 0.0], [15.0, 0.0]])
    x = torch.tensor([[0.0, 0.0], [0.0, 4.0]])
    # From (0, 0): distances 0, 1, 3, 7, 15. From (0, 4): 4, sqrt(17), 5, sqrt(65), sqrt(241).
    assert knn_distance(x, ref, 1).tolist() == pytest.approx([0.0, 4.0])
    assert knn_distance(x, ref, 3).tolist() == pytest.approx([3.0, 5.0])
    # Chunks smaller than k must give the same answer as one pass.
    assert knn_distance(x, ref, 4, chunk=2).tolist() == pytest.approx([7.0, 65 ** 0.5])


def test_knn_needs_enough_points():
    with pytest.raises(PrefDataError, match="at least k"):
        knn_distance(torch.zeros(1, 2), torch.zeros(3, 2), 5)


def test_running_std_matches_numpy_over_batches():
    rng = np.random.default_rng(0)
    stats = RunningMeanStd(epsilon=0.0)
    stats.count = 0.0
    data = [rng.normal(3.0, 2.0, size=n) for n in (5, 17, 40)]
    for batch in data:
        stats.update(batch)
    allv = np.concatenate(data)
    assert stats.mean == pytest.approx(allv.mean())
    assert stats.std == pytest.approx(allv.std())


def test_state_entropy_skips_the_point_itself_and_normalises():
    buffer = torch.tensor([[0.0], [1.0], [3.0], [6.0], [10.0], [15.0], [21.0]])
    ent = StateEntropyReward(k=2)
    r = ent(buffer[:2], buffer)
    # Point 0: others at 1, 3 -> 2nd other is 3. Point 1: others at 1 (from 0), 2 (from 3) -> 2.
    # The running std starts from a pseudo-count of 1e-4, so after one batch it is the batch's std.
    dist = np.array([3.0, 2.0])
    assert r.numpy() == pytest.approx(dist / dist.std(), rel=1e-3)


def _filled_buffer(n_episodes=3, T=10, obs_dim=2, act_dim=1, seed=0) -> OnlineBuffer:
    rng = np.random.default_rng(seed)
    buf = OnlineBuffer(n_episodes * T, obs_dim, act_dim)
    for e in range(n_episodes):
        buf.start_episode(100 + e)
        for _ in range(T):
            o, a = rng.normal(size=obs_dim).astype(np.float32), rng.uniform(-1, 1, act_dim).astype(np.float32)
            buf.add(o, a, learned_reward=0.0, true_reward=float(o.sum()), success=False, next_obs=o)
    return buf


def test_relabel_uses_the_model_not_the_true_reward():
    buf = _filled_buffer()
    calls = []

    def model(obs, act):
        calls.append(len(obs))
        return 10.0 * act[:, 0] - obs[:, 1]

    buf.relabel(model, chunk=7)
    t = buf.transitions
    assert sum(calls) == buf.size and max(calls) == 7
    np.testing.assert_allclose(t.reward[:buf.size], 10.0 * t.act[:buf.size, 0] - t.obs[:buf.size, 1], rtol=1e-6)
    assert not np.allclose(t.reward[:buf.size], buf.true_reward[:buf.size])
    # SAC samples the relabelled column.
    batch = buf.sample(5, np.random.default_rng(0))
    assert np.allclose(batch.reward.numpy()[:, 0], 10.0 * batch.act.numpy()[:, 0] - batch.obs.numpy()[:, 1])


def test_buffer_refuses_to_overflow_and_keeps_episodes():
    buf = _filled_buffer(n_episodes=2, T=5)
    starts, lengths = buf.episode_bounds()
    assert starts.tolist() == [0, 5] and lengths.tolist() == [5, 5]
    eps = buf.episodes(np.array([1]), "agent")
    np.testing.assert_array_equal(eps.reward, buf.true_reward[5:10])
    with pytest.raises(PrefDataError, match="full"):
        buf.add(np.zeros(2), np.zeros(1), 0.0, 0.0, False, np.zeros(2))


class _FakeEnsemble:
    """Members disagree exactly on pairs whose first segment starts at an odd step."""

    obs_dim, act_dim = 2, 1

    def preference_prob_members(self, obs0, act0, obs1, act1):
        spread = (obs0[:, 0, 0] % 2 == 1).astype(np.float64) * 0.4
        return np.stack([0.5 - spread, 0.5 + spread, 0.5 * np.ones_like(spread)])


def _counting_pool(n=4, T=30) -> EpisodeSet:
    # obs[:, 0] is the step index inside its episode, so a segment's first obs names its start.
    t = np.tile(np.arange(T, dtype=np.float32), n)
    return EpisodeSet(obs=np.stack([t, np.zeros_like(t)], 1), act=np.zeros((n * T, 1)), reward=t / T,
                      offsets=np.arange(n + 1) * T, source_policy=["p"] * n, source_seed=np.arange(n))


def test_disagreement_keeps_the_most_disputed_candidates():
    pool = _counting_pool()
    ep, start = select_queries(pool, 6, 5, np.random.default_rng(1), "disagreement", _FakeEnsemble(), init_factor=10)
    assert len(ep) == 12
    assert np.all(start[0::2] % 2 == 1)  # every chosen pair's first segment is a disputed one
    ep_u, start_u = select_queries(pool, 6, 5, np.random.default_rng(1), "uniform", _FakeEnsemble())
    assert len(ep_u) == 12 and not np.all(start_u[0::2] % 2 == 1)


def test_session_thresholds_follow_the_current_return():
    pool = _counting_pool()
    annotator = Annotator("equal", parse_teacher("equal"))
    low = run_session(pool, np.arange(4) + 10, 20, 5, 30, annotator, 3.0, np.random.default_rng(0),
                      np.random.default_rng(0), None, step=7, mean_return_source="test")
    high = run_session(pool, np.arange(4) + 10, 20, 5, 30, annotator, 300.0, np.random.default_rng(0),
                       np.random.default_rng(0), None, step=7)
    assert low.thresholds.thres_equal == pytest.approx(0.1 * 3.0 * 5 / 30)
    assert high.thresholds.thres_equal == pytest.approx(100 * low.thresholds.thres_equal)
    assert low.thresholds.mean_return_source == "test"
    # A huge threshold makes every answer 'equal'; the small one leaves most pairs strict.
    assert np.all(high.pairs.label == 0.5)
    assert np.mean(low.pairs.label[:, 0] == 0.5) < 0.5
    assert set(low.seg_episode.tolist()) <= {10, 11, 12, 13}


def test_label_store_points_pairs_into_the_buffer():
    buf = _filled_buffer(n_episodes=3, T=10)
    window = buf.episodes(np.arange(3), "agent")
    annotator = Annotator("oracle", parse_teacher("oracle"))
    store = LabelStore(H=4)
    for k in range(2):
        store.add(run_session(window, np.arange(3), 3, 4, 10, annotator, 1.0, np.random.default_rng(k),
                              np.random.default_rng(k), None, step=k))
    start = store.pair_starts(buf)
    assert start.shape == (6, 2) and store.n_queries == 6
    # Oracle labels recomputed from the buffer's true rewards at those steps agree with the stored ones.
    r = buf.true_reward[start[..., None] + np.arange(4)].sum(-1)
    np.testing.assert_array_equal(store.pairs.label[:, 1] == 1, r[:, 1] > r[:, 0])


def test_paper_preset_and_command_line_overrides():
    from reward_learning.online.cli import build_parser, config_from_args

    args = build_parser().parse_args(["--out", "x", "--preset", "paper", "--env", "quadruped", "--queries", "50"])
    c = config_from_args(args)
    assert (c.steps, c.unsup_steps, c.feedback, c.interval, c.sac) == (1_000_000, 9000, 1000, 30000, "paper-quadruped")
    assert c.queries == 50  # an explicit option beats the preset
    mw = config_from_args(build_parser().parse_args(["--out", "x", "--preset", "paper", "--env", "sweep-into"]))
    assert (mw.feedback, mw.queries, mw.interval, mw.sac) == (10000, 50, 5000, "paper-metaworld")
    assert config_from_args(build_parser().parse_args(["--out", "x"])).steps == 60000


def test_bad_settings_are_refused():
    from reward_learning.online.finetune import FinetuneConfig

    with pytest.raises(PrefDataError, match="teacher"):
        FinetuneConfig(teacher="grumpy")
    with pytest.raises(PrefDataError, match="mixup"):
        FinetuneConfig(mixup="beta=-1")
    with pytest.raises(PrefDataError, match="unknown env 'walkr'"):
        FinetuneConfig(env="walkr")
    with pytest.raises(PrefDataError, match="takes no --reward"):
        FinetuneConfig(baseline="sac", reward="runs/x")
    with pytest.raises(PrefDataError, match="feedback 0 keeps the reward as it starts: it needs a reward run"):
        FinetuneConfig(feedback=0)
    with pytest.raises(PrefDataError, match="feedback must be >= 0, got -1"):
        FinetuneConfig(feedback=-1, reward="runs/x")
    with pytest.raises(PrefDataError, match="feedback 0 asks none"):
        FinetuneConfig(feedback=0, reward="runs/x", pool_queries=0.5)
    with pytest.raises(PrefDataError, match="mrn steps the reward on the labels, and feedback 0 asks none"):
        FinetuneConfig(feedback=0, reward="runs/x", agent_method="mrn")


def test_labels_that_fit_count_the_sessions_before_the_last_step():
    from reward_learning.online.finetune import FinetuneConfig

    # From a reward run the first session waits one interval: 11k, 21k, ..., 91k fit in 100k steps.
    tuned = dict(env="walker", reward="rm", feedback=200, queries=20, interval=10000)
    assert FinetuneConfig(steps=100_000, **tuned).labels_that_fit() == 180
    assert FinetuneConfig(steps=101_001, **tuned).labels_that_fit() == 200  # the tenth at 101k
    assert FinetuneConfig(steps=11_000, **tuned).labels_that_fit() == 0
    scratch = FinetuneConfig(env="walker", steps=100_000, feedback=700, queries=70, interval=10000)
    assert (scratch.first_session(), scratch.labels_that_fit()) == (5000, 700)
    assert FinetuneConfig(env="walker", baseline="sac").labels_that_fit() == 0
    assert FinetuneConfig(steps=100_000, **{**tuned, "feedback": 0}).labels_that_fit() == 0  # a frozen reward
