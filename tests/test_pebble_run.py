"""Short online runs on walker (tiny networks, a few thousand steps, a few dozen labels)."""

import csv
import json
import math
import shutil

import h5py
import numpy as np
import pytest
import torch

import reward_learning
from prefdata.common.checkpoint import load_state, save_state
from prefdata.common.errors import PrefDataError
from prefdata.format import load as load_dataset
from prefdata.validate import validate
from reward_learning import TrainConfig
from reward_learning.online.cli import main
from reward_learning.online.curve import read_curve
from reward_learning.online.finetune import FinetuneConfig, finetune

pytestmark = pytest.mark.slow

TINY = ["--env", "walker", "--teacher", "mistake", "--steps", "2000", "--seed-steps", "500", "--unsup-steps", "500",
        "--interval", "250", "--queries", "10", "--feedback", "40", "--segment-length", "20", "--sac-hidden", "32,32",
        "--sac-batch", "64", "--reward-hidden", "32", "--reward-layers", "2", "--reward-epochs", "5",
        "--reset-updates", "20", "--eval-every", "1000", "--eval-episodes", "1", "--checkpoint-every", "1000",
        "--no-progress"]


def tiny_config(**overrides) -> FinetuneConfig:
    base = dict(env="walker", teacher="mistake", steps=2000, seed_steps=500, unsup_steps=500, interval=250,
                queries=10, feedback=40, segment_length=20, sac_hidden=(32, 32), sac_batch=64, reward_hidden=32,
                reward_layers=2, reward_epochs=5, reset_updates=20, eval_every=1000, eval_episodes=1,
                checkpoint_every=1000)
    return FinetuneConfig(**{**base, **overrides})


@pytest.fixture(scope="module")
def scratch_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("pebble") / "scratch"
    assert main(TINY + ["--out", str(out)]) == 0
    return out


def _curve_rows(path):
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(f)]


def test_short_run_writes_a_valid_curve_dataset_and_reward_run(scratch_run):
    summary = json.loads((scratch_run / "summary.json").read_text())
    assert summary["done"] and summary["steps"] == 2000 and summary["queries"] == 40
    assert [s["step"] for s in summary["sessions"]] == [1000, 1250, 1500, 1750]
    curve = read_curve(scratch_run / "curve.csv")
    assert [p.step for p in curve] == [0, 1000, 2000]
    assert [p.queries for p in curve] == [0, 0, 40]
    assert all(math.isfinite(p.eval_return) and math.isnan(p.eval_success) for p in curve)
    assert (scratch_run / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert validate(scratch_run / "labels.h5") == []
    with load_dataset(scratch_run / "labels.h5") as ds:
        assert len(ds) + ds.attrs["n_skipped"] == 40 and ds.attrs["env_id"] == "walker-walk"
        assert ds.segment_length == 20 and ds.heldout.n_episodes == 3
        arrays = ds.pair_arrays()
        # The stored oracle labels are the true-reward comparison of the stored segments.
        sums = arrays["reward"].sum(-1)
        np.testing.assert_array_equal(arrays["oracle_label"][:, 1] == 1, sums[:, 1] > sums[:, 0])
    model = reward_learning.load(scratch_run / "reward")
    assert (model.obs_dim, model.act_dim) == (24, 6)


def test_the_agent_trains_on_the_learned_reward_not_the_true_one(scratch_run):
    state = load_state(scratch_run / "checkpoint.safetensors")
    buf = state["buffer"]
    model = reward_learning.load(scratch_run / "reward")
    learned = model.predict(buf["transitions/obs"], buf["transitions/act"])
    mean, std = state["reward_stats"]
    # After the final feedback session every stored reward was relabelled with the final model (standardised
    # with the stats of that relabelling), and later steps were labelled by it too; the true reward
    # is stored apart and differs.
    np.testing.assert_allclose(buf["transitions/reward"], (learned - mean) / std, atol=1e-4)
    assert not np.allclose(buf["transitions/reward"], buf["true_reward"], atol=1e-2)


def test_resume_after_a_pause_equals_the_uninterrupted_run(scratch_run, tmp_path):
    out = tmp_path / "paused"
    first = finetune(tiny_config(pause_after=1000), out)
    assert first["done"] is False and first["step"] == 1000
    assert not (out / "summary.json").exists()
    finetune(tiny_config(), out, resume=True)
    assert _curve_rows(out / "curve.csv") == _curve_rows(scratch_run / "curve.csv")
    a = reward_learning.load(out / "reward").model.state_dict()
    b = reward_learning.load(scratch_run / "reward").model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    with load_dataset(out / "labels.h5") as x, load_dataset(scratch_run / "labels.h5") as y:
        np.testing.assert_array_equal(x.table.label, y.table.label)
        np.testing.assert_array_equal(x.pair_arrays()["obs"], y.pair_arrays()["obs"])


def test_a_finished_run_extended_to_more_steps_equals_the_longer_run(scratch_run, tmp_path):
    """The finished run is made a folder of a version before ``method`` became ``agent_method``
    (its config.json and checkpoint name it ``method``): it still resumes."""
    out = tmp_path / "extended"
    assert finetune(tiny_config(steps=1000), out)["steps"] == 1000
    stored = json.loads((out / "config.json").read_text())
    for part in ("identity", "config"):
        stored[part]["method"] = stored[part].pop("agent_method")
    (out / "config.json").write_text(json.dumps(stored))
    state = load_state(out / "checkpoint.safetensors")
    state["identity"]["method"] = state["identity"].pop("agent_method")
    save_state(out / "checkpoint.safetensors", state)
    assert finetune(tiny_config(), out, resume=True)["steps"] == 2000
    assert _curve_rows(out / "curve.csv") == _curve_rows(scratch_run / "curve.csv")


def test_resume_refuses_other_settings_and_existing_folders(scratch_run):
    with pytest.raises(PrefDataError, match="teacher"):
        finetune(tiny_config(teacher="oracle"), scratch_run, resume=True)
    with pytest.raises(PrefDataError, match="already exists"):
        finetune(tiny_config(), scratch_run)


def test_from_a_reward_run_and_the_true_reward_baseline(scratch_run, tmp_path, capsys):
    run = reward_learning.train(scratch_run / "labels.h5", TrainConfig(hidden=32, layers=2, epochs=3, val_fraction=0.0),
                                tmp_path / "offline")
    out = tmp_path / "from-reward"
    summary = finetune(tiny_config(reward=str(run), steps=1500, interval=500, feedback=10, mixup="beta=8",
                                   offline_labels="keep"), out)
    assert summary["started_from"]["run"] == str(run.resolve())
    assert [s["step"] for s in summary["sessions"]] == [1000]  # seed_steps + interval
    with load_dataset(scratch_run / "labels.h5") as offline:
        n_offline = len(offline)
    assert summary["sessions"][0]["reward_update"]["n_pairs"] == summary["labels"] + n_offline
    assert validate(out / "labels.h5") == []
    assert reward_learning.load(out / "reward").info["mixup"]["spec"].startswith("beta=8.0")

    # feedback 0: no query and no reward update, so the agent trains on the offline reward as it was
    # (the ablation of the online reward updates), relabelled at the sessions' steps (1000, 1500) as a
    # run with labels is. The last checkpoint (step 2000) comes after both.
    frozen = tmp_path / "frozen"
    summary = finetune(tiny_config(reward=str(run), steps=2000, interval=500, feedback=0), frozen)
    assert (summary["queries"], summary["labels"], summary["sessions"]) == (0, 0, [])
    assert "labels" not in summary["outputs"] and not (frozen / "labels.h5").exists()
    assert summary["offline_labels"] == n_offline and summary["online_labels"] == 0
    state = load_state(frozen / "checkpoint.safetensors")
    assert state["step"] == 2000 and state["n_sessions"] == 2 and state["reward"]["updates"] == []
    offline = reward_learning.load(run)
    weights = offline.model.state_dict()
    assert set(state["reward"]["ensemble"]) == set(weights)
    assert all(torch.equal(state["reward"]["ensemble"][k], weights[k]) for k in weights)
    # Relabelled at the last feedback round's step (1500) with the offline reward and standardised over the
    # buffer; the steps after it use the same stats.
    mean, std = state["reward_stats"]
    assert (mean, std) != (0.0, 1.0)
    buffer = state["buffer"]
    n = len(buffer["true_reward"])
    raw = offline.predict(buffer["transitions/obs"][:n], buffer["transitions/act"][:n]).astype(np.float64)
    np.testing.assert_allclose(buffer["transitions/reward"][:n], (raw - mean) / std, rtol=1e-4, atol=1e-4)
    assert mean == pytest.approx(raw[:1500].mean(), rel=1e-4) and std == pytest.approx(raw[:1500].std(), rel=1e-4)

    base = tmp_path / "sac"
    assert main(TINY + ["--baseline", "sac", "--steps", "1000", "--out", str(base), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["queries"] == 0 and "labels" not in printed["outputs"] and not (base / "labels.h5").exists()
    curve = read_curve(base / "curve.csv")
    assert all(math.isnan(p.eval_learned_return) for p in curve)
    state = load_state(base / "checkpoint.safetensors")
    np.testing.assert_array_equal(state["buffer"]["transitions/reward"], state["buffer"]["true_reward"])


def test_a_reward_run_of_other_dims_is_refused(tmp_path, capsys):
    from prefdata.cli import main as prefdata_main

    data = tmp_path / "synthetic.h5"
    assert prefdata_main(["generate", "--env", "synthetic", "--n", "50", "--heldout", "2", "--out", str(data)]) == 0
    run = reward_learning.train(data, TrainConfig(hidden=8, layers=1, epochs=1, val_fraction=0.0), tmp_path / "syn")
    out = tmp_path / "never"
    with pytest.raises(PrefDataError, match="obs_dim=8, act_dim=2.*walker.*obs_dim=24, act_dim=6"):
        finetune(tiny_config(reward=str(run)), out)
    assert not out.exists()
    capsys.readouterr()
    assert main(TINY + ["--reward", str(run), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "Traceback" not in err and not out.exists()


def test_curve_overlay_command(scratch_run, tmp_path):
    from reward_learning.online.curve import main as curve_main

    out = tmp_path / "overlay.png"
    assert curve_main([f"{scratch_run}=PEBBLE", f"{scratch_run}=again", "--out", str(out)]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG"


def test_metaworld_run_measures_success(tmp_path):
    out = tmp_path / "door"
    summary = finetune(tiny_config(env="door-open", steps=1000, seed_steps=200, unsup_steps=200, interval=200,
                                   feedback=10, queries=5, eval_every=500, segment_length=None), out)
    curve = read_curve(out / "curve.csv")
    assert [p.step for p in curve] == [0, 500, 1000]
    assert all(p.eval_success in (0.0, 1.0) for p in curve)  # one episode per evaluation
    assert validate(out / "labels.h5") == []
    with load_dataset(out / "labels.h5") as ds:
        assert ds.segment_length == 25 and ds.pool.success is not None and ds.heldout.success is not None
    assert summary["queries"] == 10


def test_pool_queries_resume_after_a_pause_equals_the_uninterrupted_run(scratch_run, tmp_path):
    """Fine-tuning with agent-against-pool queries: a run paused between its two sessions and
    resumed ends with the same curve, reward weights and pool labels as the uninterrupted one."""
    run = reward_learning.train(scratch_run / "labels.h5", TrainConfig(hidden=32, layers=2, epochs=3, val_fraction=0.0),
                                tmp_path / "offline")
    settings = dict(reward=str(run), steps=1500, interval=250, feedback=20, pool_queries=0.5, pool_ratio=0.25,
                    checkpoint_every=100)
    whole = finetune(tiny_config(**settings), tmp_path / "whole")
    assert whole["pool_labels"] > 0 and [s["n_pool_queries"] for s in whole["sessions"]] == [5, 5]
    out = tmp_path / "paused"
    assert finetune(tiny_config(**settings, pause_after=1000), out)["done"] is False
    finetune(tiny_config(**settings), out, resume=True)
    assert _curve_rows(out / "curve.csv") == _curve_rows(tmp_path / "whole" / "curve.csv")
    a = reward_learning.load(out / "reward").model.state_dict()
    b = reward_learning.load(tmp_path / "whole" / "reward").model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    pa, pb = (load_state(p / "checkpoint.safetensors")["pool_labels"] for p in (out, tmp_path / "whole"))
    assert all(np.array_equal(pa[k], pb[k]) for k in pb)


def test_fine_tuning_from_an_offline_iql_agent(scratch_run, tmp_path, capsys):
    """--init-policy: SAC starts from a `reward-eval policy` run on the same reward (observations
    standardised, as the policy check's grid runs it): its first evaluation is the IQL run's final
    one, episode for episode; labels are counted offline and online; a paused and resumed run equals
    the uninterrupted one; a folder without the agent, an IQL run on another reward, on another reward
    scale or with other network widths are one line each, exit 2, nothing written."""
    from eval.cli import main as eval_main

    data = scratch_run / "labels.h5"
    run = reward_learning.train(data, TrainConfig(hidden=32, layers=2, epochs=3, val_fraction=0.0), tmp_path / "offline")
    iql = tmp_path / "iql"
    assert eval_main(["policy", str(run), "--dataset", str(data), "--out", str(iql), "--steps", "40", "--eval-every",
                      "20", "--eval-episodes", "1", "--hidden", "32,32", "--normalize-obs", "--json"]) == 0
    iql_summary = json.loads(capsys.readouterr().out)
    settings = dict(reward=str(run), init_policy=str(iql), sac_hidden=None, steps=1500, interval=500, feedback=10,
                    pool_ratio=0.5, checkpoint_every=100)
    whole = finetune(tiny_config(**settings), tmp_path / "whole")
    first = load_state(tmp_path / "whole" / "checkpoint.safetensors")["curve"][0]  # unrounded, unlike curve.csv
    assert first["step"] == 0 and first["eval_return"] == iql_summary["final_return"]
    with load_dataset(data) as ds:
        assert whole["offline_labels"] == len(ds) and whole["online_labels"] == whole["labels"] > 0
    assert whole["initial_policy"]["reward"] == "learned" and whole["initial_policy"]["n_updates"] == 40
    assert json.loads((tmp_path / "whole" / "config.json").read_text())["sac"]["hidden"] == [32, 32]

    out = tmp_path / "paused"
    assert finetune(tiny_config(**settings, pause_after=1000), out)["done"] is False
    finetune(tiny_config(**settings), out, resume=True)
    assert _curve_rows(out / "curve.csv") == _curve_rows(tmp_path / "whole" / "curve.csv")
    a, b = (load_state(p / "checkpoint.safetensors")["agent"] for p in (out, tmp_path / "whole"))
    assert all(torch.equal(a["actor"][k], b["actor"][k]) for k in b["actor"])
    assert all(torch.equal(a["critic"][k], b["critic"][k]) for k in b["critic"])

    # without pool replay the pool's rewards still join every standardisation: the scale IQL's critics know
    from reward_learning.online.finetune import Finetune

    bare = Finetune(tiny_config(**{**settings, "pool_ratio": 0.0}), tmp_path / "bare", False)
    assert bare.pool is None and bare.stats_pool is not None
    start = bare.reward_stats
    values = bare.agent_reward(bare.stats_pool.obs, bare.stats_pool.act).astype(np.float64)
    assert start == pytest.approx((values.mean(), values.std()))
    bare.relabel()  # nothing in the agent's buffer yet: the statistics are the pool's alone, as at the start
    assert bare.reward_stats == pytest.approx(start)
    assert not (tmp_path / "bare").exists()

    other = reward_learning.train(data, TrainConfig(hidden=32, layers=2, epochs=2, seed=1, val_fraction=0.0),
                                  tmp_path / "other")
    empty = tmp_path / "empty"
    empty.mkdir()
    unfinished = tmp_path / "unfinished"
    shutil.copytree(iql, unfinished)
    (unfinished / "INCOMPLETE").write_text("")
    elsewhere = tmp_path / "elsewhere.h5"
    shutil.copy(data, elsewhere)
    with h5py.File(elsewhere, "r+") as f:  # another file: the same arrays, one attribute more
        f.attrs["copied_by"] = "test"
    moved = reward_learning.train(elsewhere, TrainConfig(hidden=32, layers=2, epochs=1, val_fraction=0.0),
                                  tmp_path / "moved")
    scaled = tmp_path / "iql-return-range"  # IQL's critics in other reward units than fine-tuning's
    assert eval_main(["policy", str(run), "--dataset", str(data), "--out", str(scaled), "--steps", "20", "--eval-every",
                      "20", "--eval-episodes", "1", "--hidden", "32,32", "--reward-scale", "return-range"]) == 0
    base = ["--reward-run", str(run), "--init-policy", str(iql), "--steps", "1500", "--interval", "500"]
    for argv, message in (
            (["--reward-run", str(run), "--init-policy", str(scaled)], "IQL scaled its reward by return-range"),
            (["--reward-run", str(run), "--init-policy", str(empty)], "no agent.safetensors there"),
            (["--reward-run", str(other), "--init-policy", str(iql)], "its critics learned the reward of"),
            (["--reward-run", str(run), "--init-policy", str(unfinished)], "the policy check has not finished"),
            (["--reward-run", str(moved), "--init-policy", str(iql)], "the agent's pool must be the reward run's"),
            (base + ["--sac-hidden", "64,64"], "the initial policy's networks are [32, 32] wide")):
        never = tmp_path / "never"
        capsys.readouterr()
        args = [a for a in TINY if a not in ("--sac-hidden", "32,32")] + argv + ["--out", str(never)]
        assert main(args) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1 and not never.exists()


def test_fine_tuning_from_a_percent_bc_start_standardises_over_the_episodes_it_kept(scratch_run, tmp_path, capsys):
    """--init-policy from a run on the pool's top episodes (--keep-top, 50% BC with its critics
    trained): the agent's reward starts on the statistics of the transitions that run kept, the
    scale its critics learned, not the whole pool's; the replayed pool (pool_ratio 0.5) is the whole
    pool but its rewards do not join the standardisation, the agent's own transitions and the kept
    ones do."""
    from eval.cli import main as eval_main
    from reward_learning.online.finetune import Finetune

    data = scratch_run / "labels.h5"
    run = reward_learning.train(data, TrainConfig(hidden=32, layers=2, epochs=3, val_fraction=0.0), tmp_path / "offline")
    bc = tmp_path / "bc"
    assert eval_main(["policy", str(run), "--dataset", str(data), "--out", str(bc), "--steps", "20", "--eval-every",
                      "20", "--eval-episodes", "1", "--hidden", "32,32", "--keep-top", "0.5", "--temperature", "0",
                      "--train-critics", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    ft = Finetune(tiny_config(reward=str(run), init_policy=str(bc), sac_hidden=None, pool_ratio=0.5), tmp_path / "ft",
                  False)
    assert ft.pool is not None and ft.stats_pool is not None
    assert ft.stats_pool.size == summary["transitions"] < ft.pool.size  # the kept episodes' transitions
    kept = ft.agent_reward(ft.stats_pool.obs, ft.stats_pool.act).astype(np.float64)
    whole = ft.agent_reward(ft.pool.obs, ft.pool.act).astype(np.float64)
    assert ft.reward_stats == pytest.approx((kept.mean(), kept.std()))
    assert abs(kept.mean() - whole.mean()) > 1e-3  # the whole pool's statistics would be another scale
    ft.relabel()  # nothing in the agent's buffer yet: the kept transitions' statistics alone, as at the start
    assert ft.reward_stats == pytest.approx((kept.mean(), kept.std()))
    assert not (tmp_path / "ft").exists()
    # a kept set that does not match the run's own count is refused, not used
    summary_path = bc / "summary.json"
    changed = {**json.loads(summary_path.read_text()), "transitions": summary["transitions"] + 1}
    summary_path.write_text(json.dumps(changed))
    with pytest.raises(PrefDataError, match="ranking them again here kept"):
        Finetune(tiny_config(reward=str(run), init_policy=str(bc), sac_hidden=None, pool_ratio=0.5), tmp_path / "ft2",
                 False)
