"""reward-eval policy's pool and reward for IQL: the reward standardised by default, or IQL's
return-range scaling (times 1000 over the range of the pool's episode returns, not shifted); the
pool's best episodes alone with --keep-top (%BC with --temperature 0); a run's identity holds each
option only when it is not the default."""

import numpy as np
import pytest
from conftest import make_dataset

from eval.policy import PolicyCheckConfig, pool_transitions
from prefdata.common.errors import PrefDataError


def test_return_range_scales_by_1000_over_the_episode_return_range_and_standardise_is_the_default(tmp_path):
    path = make_dataset(tmp_path / "d.h5", episodes=6)
    std = pool_transitions(str(path), "true", None)
    rr = pool_transitions(str(path), "true", None, "return-range")
    from prefdata.format import load

    with load(path) as ds:
        raw, offsets = np.asarray(ds.pool.reward, np.float64), np.asarray(ds.pool.offsets)
    kept = raw[rr.source_index]
    episode = np.searchsorted(offsets, rr.source_index, side="right") - 1
    returns = np.array([kept[episode == e].sum() for e in range(len(offsets) - 1)])
    expected = (kept * 1000.0 / (returns.max() - returns.min())).astype(np.float32)
    np.testing.assert_array_equal(rr.reward[:rr.size], expected)
    r = std.reward[:std.size].astype(np.float64)
    assert abs(r.mean()) < 1e-5 and r.std() == pytest.approx(1.0, abs=1e-5)
    zero = pool_transitions(str(path), "zero", None, "return-range")
    assert not zero.reward[:zero.size].any()


def _episode_returns(path):
    from prefdata.format import load

    with load(path) as ds:
        raw, offsets = np.asarray(ds.pool.reward, np.float64), np.asarray(ds.pool.offsets)
    full = pool_transitions(str(path), "zero", None)
    episode = np.searchsorted(offsets, full.source_index, side="right") - 1
    return raw, offsets, np.bincount(episode, weights=raw[full.source_index], minlength=len(offsets) - 1)


def test_keep_top_trains_on_the_best_episodes_by_the_rewards_return_and_scales_over_them(tmp_path):
    path = make_dataset(tmp_path / "d.h5", episodes=8)
    raw, offsets, returns = _episode_returns(path)
    top = pool_transitions(str(path), "true", None, keep_top=0.25)
    episode = np.searchsorted(offsets, top.source_index, side="right") - 1
    assert sorted(set(episode)) == sorted(np.argsort(returns)[::-1][:2])  # ceil(0.25 * 8) = 2 episodes
    steps = np.concatenate([np.arange(offsets[e], offsets[e + 1] - 1) for e in sorted(set(episode))])
    np.testing.assert_array_equal(top.source_index, steps)  # every transition of the kept episodes, in order
    kept = raw[top.source_index]
    full = pool_transitions(str(path), "zero", None)
    same = np.isin(full.source_index, steps)
    for name in ("obs", "act", "next_obs"):
        np.testing.assert_array_equal(getattr(top, name)[:top.size], getattr(full, name)[:full.size][same])
    np.testing.assert_allclose(top.reward[:top.size], (kept - kept.mean()) / kept.std(), rtol=1e-5, atol=1e-5)
    assert pool_transitions(str(path), "zero", None, keep_top=0.25).size == pool_transitions(str(path), "zero", None).size


def test_return_range_with_keep_top_is_taken_over_the_kept_episodes_alone(tmp_path):
    path = make_dataset(tmp_path / "d.h5", episodes=8)
    raw, offsets, returns = _episode_returns(path)
    top = pool_transitions(str(path), "true", None, "return-range", keep_top=0.5)
    kept = np.sort(np.argsort(returns)[::-1][:4])
    span = returns[kept].max() - returns[kept].min()
    np.testing.assert_array_equal(top.reward[:top.size], (raw[top.source_index] * (1000.0 / span)).astype(np.float32))
    from prefdata.rl.buffer import ReplayBuffer

    with pytest.raises(PrefDataError, match="the selection has shape"):
        ReplayBuffer.select(top, np.ones(top.size + 1, bool))


def test_top_episodes_keeps_ties_at_the_threshold():
    from prefdata.rl.buffer import top_episodes

    assert top_episodes(np.array([1.0, 3.0, 2.0, 3.0]), 0.25).tolist() == [False, True, False, True]
    assert top_episodes(np.array([1.0, 3.0, 2.0, 0.0]), 0.5).tolist() == [False, True, True, False]
    assert top_episodes(np.zeros(5), 0.1).all()
    assert top_episodes(np.array([1.0, 2.0]), 1.0).all()


def test_the_option_is_checked_and_joins_the_identity_only_when_set():
    base = PolicyCheckConfig(dataset="d.h5", reward="true")
    assert "reward_scale" not in base.identity()
    assert PolicyCheckConfig(dataset="d.h5", reward="true", reward_scale="return-range").identity()["reward_scale"] == \
        "return-range"
    with pytest.raises(PrefDataError, match="--reward-scale must be one of standardise, return-range"):
        PolicyCheckConfig(dataset="d.h5", reward="true", reward_scale="minmax")
    assert "keep_top" not in base.identity()
    assert PolicyCheckConfig(dataset="d.h5", reward="true", keep_top=0.1, temperature=0.0).identity()["keep_top"] == 0.1
    for bad in (0.0, 1.5, -0.1):
        with pytest.raises(PrefDataError, match=r"--keep-top must be a number in \(0, 1\]"):
            PolicyCheckConfig(dataset="d.h5", reward="true", keep_top=bad)
    from eval.policy import policy_settings

    for bad in ("0.1", True):  # a grid's [policy] table: one line, not a traceback
        with pytest.raises(PrefDataError, match="--keep-top must be a number"):
            policy_settings({"keep_top": bad})
    with pytest.raises(PrefDataError, match="--train-critics needs --temperature 0"):
        policy_settings({"train_critics": True})
    assert policy_settings({"keep_top": 0.1, "temperature": 0.0, "train_critics": True})["train_critics"] is True
    assert "keep_top" not in policy_settings({"keep_top": 1})  # the default: cells keep their keys
    with pytest.raises(PrefDataError, match="--temperature must be >= 0"):
        PolicyCheckConfig(dataset="d.h5", reward="true", temperature=-1.0)


def test_grid_tables_refuse_a_fractional_final_episodes_and_an_online_return_range(tmp_path):
    from bench.cells.online import _start_settings
    from eval.policy import policy_settings

    assert policy_settings({"final_episodes": 100})["final_episodes"] == 100
    for bad in (100.0, "100", True):
        with pytest.raises(PrefDataError, match="final_episodes must be a whole number"):
            policy_settings({"final_episodes": bad})
    with pytest.raises(PrefDataError, match="reward_scale must be 'standardise' in an online grid"):
        _start_settings({"reward_scale": "return-range"}, {"seed": 0})
    assert _start_settings({"steps": 10}, {"seed": 0})["steps"] == 10


def test_rescoring_refuses_a_run_it_cannot_read_before_any_episode(tmp_path, capsys):
    from bench.reports import policy_rescore

    run = tmp_path / "run"
    run.mkdir()
    (run / "policy.safetensors").write_bytes(b"")
    (run / "summary.json").write_text('{"done": true}')
    (run / "config.json").write_text("{broken")
    assert policy_rescore.main([str(run), "--episodes", "5"]) == 2
    err = capsys.readouterr().err
    assert "cannot be read" in err and len(err.strip().splitlines()) == 1
