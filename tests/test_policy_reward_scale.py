"""reward-eval policy's reward scaling for IQL: standardised by default, or IQL's return-range
scaling (times 1000 over the range of the pool's episode returns, not shifted); a run's identity
holds the option only when it is not the default."""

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


def test_the_option_is_checked_and_joins_the_identity_only_when_set():
    base = PolicyCheckConfig(dataset="d.h5", reward="true")
    assert "reward_scale" not in base.identity()
    assert PolicyCheckConfig(dataset="d.h5", reward="true", reward_scale="return-range").identity()["reward_scale"] == \
        "return-range"
    with pytest.raises(PrefDataError, match="--reward-scale must be one of standardise, return-range"):
        PolicyCheckConfig(dataset="d.h5", reward="true", reward_scale="minmax")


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
