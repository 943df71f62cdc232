"""Pools from the simulators through ``prefdata generate``: every task, every teacher, determinism,
query selection and bad input."""


import numpy as np
import pytest

from prefdata.cli import main
from prefdata.common.errors import PrefDataError
from prefdata.envs import ENVS, make_env
from prefdata.format import load
from prefdata.generate import GenerateConfig, generate
from prefdata.policy import save_snapshot
from prefdata.queries import entropy_scores, select_queries
from prefdata.reward_model import ENTRY_POINT_GROUP
from prefdata.rollouts import SimulatorSource, collect, random_behaviour
from prefdata.sources import known_envs, resolve
from prefdata.teachers import PRESETS
from prefdata.validate import validate


def test_sources_know_the_nine_tasks():
    assert set(ENVS) <= set(known_envs())
    with pytest.raises(PrefDataError, match="unknown env 'pendulum'"):
        resolve("pendulum")


@pytest.mark.slow
@pytest.mark.parametrize("name", list(ENVS))
def test_generate_on_every_task(name, tmp_path):
    out = tmp_path / f"{name}.h5"
    full_id = ENVS[name].env_id
    assert main(["generate", "--env", full_id, "--n", "20", "--teacher", "mistake", "--episodes", "1",
                 "--heldout", "1", "--out", str(out), "--json"]) == 0
    assert validate(out) == []
    with load(out) as ds:
        spec = ENVS[name]
        env = make_env(name)
        assert ds.attrs["env"] == name and ds.attrs["segment_length"] == spec.default_segment_length
        assert ds.attrs["obs_dim"] == env.obs_dim and ds.attrs["act_dim"] == env.act_dim
        assert ds.attrs["obs_keys"] == env.obs_keys
        assert ds.pool.n_steps == spec.episode_length and ds.heldout.n_episodes == 1
        assert ds.pool.physics.shape[1] == len(env.physics_state())
        assert ds.pool.physics_layout["env"] == name
        assert ds.heldout.physics is None  # only the pool, which annotate renders, records physics
        assert (ds.pool.success is not None) == (spec.domain == "metaworld")
        obs = ds.pair_arrays()["obs"]
        assert obs.shape[1:] == (2, spec.default_segment_length, env.obs_dim)


@pytest.mark.slow
@pytest.mark.parametrize("teacher", list(PRESETS))
def test_every_teacher_on_cheetah(teacher, tmp_path):
    out = tmp_path / "c.h5"
    config = GenerateConfig(n_pairs=200, annotators=_annotators(teacher), n_pool_episodes=1, n_heldout=1)
    generate(resolve("cheetah"), config, out)
    assert validate(out) == []
    with load(out) as ds:
        assert ds.attrs["teacher"] == teacher
        assert len(ds) + ds.attrs["n_skipped"] == 200
        if teacher == "mistake":
            assert 0.03 < ds.table.corrupted.mean() < 0.2


def _annotators(spec):
    from prefdata.teachers import Annotator, parse_teacher

    params = parse_teacher(spec)
    return [Annotator(name=params.name, params=params)]


@pytest.mark.slow
def test_same_seed_same_episodes_and_same_file(tmp_path):
    source = SimulatorSource("door-open")
    a, b, c = source.episodes(3, seed=11), source.episodes(3, seed=11), source.episodes(3, seed=12)
    np.testing.assert_array_equal(a.obs, b.obs)
    np.testing.assert_array_equal(a.physics, b.physics)
    assert not np.array_equal(a.obs, c.obs)
    labels = [b.label for b in source.behaviours]
    assert list(a.source_policy) == [labels[i % len(labels)] for i in range(3)]  # round-robin
    config = GenerateConfig(n_pairs=50, annotators=_annotators("mistake"), n_pool_episodes=1, n_heldout=1)
    generate(resolve("cheetah"), config, tmp_path / "1.h5")
    generate(resolve("cheetah"), config, tmp_path / "2.h5")
    with load(tmp_path / "1.h5") as x, load(tmp_path / "2.h5") as y:
        np.testing.assert_array_equal(x.pool.obs, y.pool.obs)
        np.testing.assert_array_equal(x.table.label, y.table.label)
        np.testing.assert_array_equal(x.heldout.reward, y.heldout.reward)


def test_rollout_step_alignment():
    env = make_env("cheetah")
    episodes = collect(env, [random_behaviour(env.act_dim)], 1, seed=3)
    ep = episodes.episode(0)
    # Replaying the recorded actions from the recorded seed gives the recorded observations and rewards.
    o = env.reset(ep.source_seed)
    np.testing.assert_array_equal(o, ep.obs[0])
    for t in range(5):
        o, r, _ = env.step(ep.act[t])
        assert np.float32(r) == ep.reward[t]
        np.testing.assert_array_equal(o, ep.obs[t + 1])
    assert ep.physics.shape == (1000, 18)


def _snapshot(path, obs_dim, act_dim, env="walker"):
    rng = np.random.default_rng(0)
    arrays = {"w0": rng.standard_normal((8, obs_dim)), "b0": np.zeros(8),
              "w1": rng.standard_normal((2 * act_dim, 8)), "b1": np.zeros(2 * act_dim)}
    return save_snapshot(path, arrays, {"env": env, "obs_dim": obs_dim, "act_dim": act_dim})


def test_snapshot_with_wrong_dims_is_refused(tmp_path):
    wrong = _snapshot(tmp_path / "w.safetensors", 17, 6, env="cheetah")
    with pytest.raises(PrefDataError, match="obs_dim 17 .* walker has obs_dim 24"):
        SimulatorSource("walker", snapshots=[wrong])
    right = _snapshot(tmp_path / "r.safetensors", 24, 6)
    source = SimulatorSource("walker", snapshots=[right], random=False)
    assert [b.label for b in source.behaviours] == ["r+noise0.1"]


def test_broken_snapshot_files_are_refused(tmp_path):
    broken = tmp_path / "b.safetensors"
    broken.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json")
    with pytest.raises(PrefDataError, match="not a readable safetensors"):
        SimulatorSource("walker", snapshots=[broken])
    with pytest.raises(PrefDataError, match="does not exist"):
        SimulatorSource("walker", snapshots=[tmp_path / "missing.safetensors"])
    from safetensors.numpy import save_file

    save_file({"x": np.zeros(3, np.float32)}, str(tmp_path / "foreign.safetensors"))
    with pytest.raises(PrefDataError, match="not a prefdata actor"):
        SimulatorSource("walker", snapshots=[tmp_path / "foreign.safetensors"])


def test_unknown_env_from_generate(tmp_path, capsys):
    assert main(["generate", "--env", "walker-run", "--n", "5", "--out", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err
    assert "unknown env 'walker-run'" in err and "Traceback" not in err
    assert not (tmp_path / "x.h5").exists()


def test_pool_mixes_choose_and_share_the_behaviours():
    """uniform keeps today's behaviours and description (so cached pools keep their keys);
    medium-replay keeps the random policy and the snapshots at most half as good as the best;
    +expert adds the best snapshot for every tenth episode, the rest shared evenly."""
    from prefdata.rollouts import MEDIUM

    uniform = SimulatorSource("walker")
    assert "mix" not in uniform.describe() and uniform.describe() == SimulatorSource("walker", mix="uniform").describe()
    returns = {b.label: b.info["eval_return"] for b in uniform.behaviours if b.info.get("kind") == "snapshot"}
    top = max(returns.values())
    mr = SimulatorSource("walker", mix="medium-replay")
    labels = [b.label for b in mr.behaviours]
    assert labels[-1] == "random" and {k for k, v in returns.items() if v <= MEDIUM * top} == set(labels[:-1])
    assert mr.describe()["mix"] == "medium-replay" and mr.describe() != uniform.describe()
    mx = SimulatorSource("walker", mix="medium-replay+expert")
    assert [b.label for b in mx.behaviours] == [*labels, max(returns, key=returns.__getitem__)]
    assert mx._assign is not None
    which = [mx._assign(i) for i in range(100)]
    assert [i for i, w in enumerate(which) if w == len(labels)] == list(range(9, 100, 10))
    low = [w for w in which if w < len(labels)]
    assert low[:len(labels)] == list(range(len(labels))) and max(np.bincount(low)) - min(np.bincount(low)) <= 1
    with pytest.raises(PrefDataError, match="pool mix must be one of"):
        SimulatorSource("walker", mix="expert")
    quarter = SimulatorSource("walker", mix="medium-replay+expert", expert_share=0.25)
    assert [i for i in range(40) if quarter._assign(i) == len(labels)] == list(range(3, 40, 4))
    assert quarter.describe()["expert_share"] == 0.25 and "expert_share" not in mx.describe()
    with pytest.raises(PrefDataError, match="1 / k for an integer k >= 2"):
        SimulatorSource("walker", mix="medium-replay+expert", expert_share=0.3)
    with pytest.raises(PrefDataError, match="a setting of the medium-replay\\+expert and medium\\+expert pool mixes"):
        SimulatorSource("walker", expert_share=0.25)
    # medium+expert: one medium policy (the best snapshot at or below MEDIUM of the best) and the best
    me = SimulatorSource("walker", mix="medium+expert", expert_share=0.25)
    medium = max((k for k, v in returns.items() if v <= MEDIUM * top), key=returns.__getitem__)
    assert [b.label for b in me.behaviours] == [medium, max(returns, key=returns.__getitem__)]
    assert [me._assign(i) for i in range(8)] == [0, 0, 0, 1, 0, 0, 0, 1]
    assert me.describe()["mix"] == "medium+expert" and me.describe()["expert_share"] == 0.25


def test_generate_with_a_pool_mix(tmp_path, capsys):
    out = tmp_path / "w.h5"
    assert main(["generate", "--env", "walker", "--pool-mix", "medium-replay+expert", "--n", "10", "--episodes",
                 "10", "--heldout", "1", "--out", str(out), "--json"]) == 0
    assert validate(out) == []
    with load(out) as ds:
        policies = list(ds.pool.source_policy)
    assert policies[9] == "walker-step190000+noise0.1" and policies.count(policies[9]) == 1
    assert main(["generate", "--env", "synthetic", "--pool-mix", "medium-replay", "--out", str(tmp_path / "s.h5")]) == 2
    err = capsys.readouterr().err
    assert "--pool-mix medium-replay" in err and "not a simulator task" in err and "Traceback" not in err
    assert not (tmp_path / "s.h5").exists()


def test_selection_maths():
    probs = np.array([[0.5, 0.9, 0.1, 0.5], [0.5, 0.1, 0.1, 0.6], [0.5, 0.5, 0.1, 0.4]])
    assert list(select_queries("disagreement", probs, 2)) == [1, 3]
    ent = entropy_scores(probs)
    assert np.isclose(ent[0], np.log(2)) and ent[2] < ent[3] < ent[0]
    assert list(select_queries("entropy", probs, 2)) == [0, 3]
    with pytest.raises(PrefDataError, match="unknown query selection"):
        select_queries("random", probs, 1)
    with pytest.raises(PrefDataError, match="in \\[0, 1\\]"):
        select_queries("entropy", probs + 1, 1)


class FakeEnsemble:
    """Members disagree most on pairs whose first segments' summed first observation is large."""

    obs_dim, act_dim = 8, 2

    def preference_prob_members(self, obs0, act0, obs1, act1):
        score = obs0[..., 0].sum(axis=1)
        spread = 1 / (1 + np.exp(-score))
        return np.stack([0.5 + 0.45 * spread, 0.5 - 0.45 * spread, np.full_like(spread, 0.5)])


@pytest.fixture
def fake_loader(tmp_path, monkeypatch):
    """A package installed beside the test that registers a loader returning FakeEnsemble in the
    entry-point group prefdata looks reward models up in (as reward_learning does)."""
    site = tmp_path / "site"
    info = site / "fake_reward_loader-0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-reward-loader\nVersion: 0\n")
    (info / "entry_points.txt").write_text(
        f"[{ENTRY_POINT_GROUP}]\nfake = fake_reward_loader:load\n")
    (site / "fake_reward_loader.py").write_text("from tests.test_rollouts import FakeEnsemble\n\n\n"
                                               "def load(run_dir):\n    return FakeEnsemble()\n")
    monkeypatch.syspath_prepend(str(site))


def test_disagreement_queries_through_generate(tmp_path, fake_loader):
    base = dict(n_pairs=30, annotators=_annotators("oracle"), n_pool_episodes=5, n_heldout=0)
    generate(resolve("synthetic"), GenerateConfig(**base), tmp_path / "u.h5")
    generate(resolve("synthetic"), GenerateConfig(query="disagreement", reward_run="fake", **base),
             tmp_path / "d.h5")
    with load(tmp_path / "u.h5") as u, load(tmp_path / "d.h5") as d:
        assert d.attrs["query_selection"] == "disagreement"
        assert d.attrs["query_selection_details"]["n_candidates"] == 300
        score_u = u.pair_arrays()["obs"][:, 0, :, 0].sum(axis=1)
        score_d = d.pair_arrays()["obs"][:, 0, :, 0].sum(axis=1)
        # The selected pairs are the top 10 % by the fake model's disagreement.
        assert score_d.min() > np.median(score_u)


def test_non_uniform_query_needs_a_reward_run(tmp_path, capsys):
    with pytest.raises(PrefDataError, match="--reward-run"):
        GenerateConfig(annotators=_annotators("oracle"), query="entropy")
    code = main(["generate", "--env", "synthetic", "--n", "5", "--query", "entropy", "--reward-run",
                   str(tmp_path / "none"), "--out", str(tmp_path / "e.h5")])
    assert code == 2
    assert "reward" in capsys.readouterr().err
    assert not (tmp_path / "e.h5").exists()


def test_reward_model_with_other_dims_is_refused(tmp_path, fake_loader):
    config = GenerateConfig(n_pairs=5, annotators=_annotators("oracle"), n_pool_episodes=1, n_heldout=1,
                            query="entropy", reward_run="fake")
    with pytest.raises(PrefDataError, match="reward model takes obs_dim 8"):
        generate(resolve("synthetic", obs_dim=5), config, tmp_path / "x.h5")
    assert not (tmp_path / "x.h5").exists()


@pytest.mark.slow
def test_entropy_queries_with_a_real_reward_run(tmp_path):
    """Integration with the reward_learning package (runs where that package is installed)."""
    import reward_learning.cli as reward_cli
    base = dict(annotators=_annotators("oracle"), n_pool_episodes=5, n_heldout=1)
    generate(resolve("synthetic"), GenerateConfig(n_pairs=100, **base), tmp_path / "train.h5")
    assert reward_cli.main([str(tmp_path / "train.h5"), "--out", str(tmp_path / "rm"), "--hidden", "16",
                            "--layers", "1", "--epochs", "2"]) == 0
    generate(resolve("synthetic"), GenerateConfig(n_pairs=20, query="entropy", reward_run=str(tmp_path / "rm"),
                                                  seed=1, **base), tmp_path / "e.h5")
    with load(tmp_path / "e.h5") as ds:
        assert len(ds) == 20 and ds.attrs["query_selection_details"]["n_candidates"] == 200
    assert validate(tmp_path / "e.h5") == []


@pytest.mark.slow
def test_shipped_zoo_snapshots_fit_their_tasks():
    import json

    from prefdata.policy import load_snapshot
    from prefdata.rollouts import check_policy_fits, zoo_dir, zoo_snapshots

    index = json.loads((zoo_dir() / "index.json").read_text())
    assert "walker" in index
    for env_name in index:
        files = zoo_snapshots(env_name)
        assert len(files) >= 3
        env = make_env(env_name)
        returns = []
        for f in files:
            policy = load_snapshot(f)
            check_policy_fits(policy, env)
            returns.append(policy.meta["eval_return"])
        assert policy.meta["train_step"] > 0 and max(returns) > returns[0]


def test_a_snapshot_has_the_same_bytes_in_every_process(tmp_path):
    """safetensors writes a metadata table in hash order, which differs between processes; the
    snapshot's table is written in key order, so the same snapshot is the same bytes."""
    import subprocess
    import sys

    code = ("import numpy as np, sys; from prefdata.policy import save_snapshot; "
            "save_snapshot(sys.argv[1], {'w0': np.ones((4, 3), np.float32), 'b0': np.zeros(4, np.float32)}, "
            "{'env': 'cheetah', 'obs_dim': 3, 'act_dim': 2, 'hidden': [], 'seed': 0, 'eval_return': 1.5})")
    for i in range(4):
        subprocess.run([sys.executable, "-c", code, str(tmp_path / f"{i}.safetensors")], check=True)
    assert len({(tmp_path / f"{i}.safetensors").read_bytes() for i in range(4)}) == 1
