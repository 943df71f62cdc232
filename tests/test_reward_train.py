"""Training runs on synthetic data: learning under label noise, determinism, resume, run folders, API."""

import json

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file

import reward_learning as rl
from prefdata.common.errors import PrefDataError
from prefdata.generate import GenerateConfig, generate
from prefdata.synthetic import SyntheticSource, true_reward
from prefdata.teachers import Annotator, parse_teacher
from reward_learning import run as runs

SMALL = dict(hidden=32, layers=2, epochs=4, batch=64)


def make_dataset(path, n, teacher="oracle", seed=0, crowd=None, obs_dim=8):
    annotators = crowd or [Annotator(name=teacher, params=parse_teacher(teacher))]
    config = GenerateConfig(n_pairs=n, annotators=annotators, crowd_mode="all" if crowd else "split",
                            n_pool_episodes=20, n_heldout=0, seed=seed)
    return generate(SyntheticSource(obs_dim=obs_dim), config, path)


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    """1000 queries, 20% of labels flipped (B-Pref 'mistake' teacher)."""
    return make_dataset(tmp_path_factory.mktemp("data") / "noisy.h5", 1000, "mistake,eps_mistake=0.2")


def weights(run_dir):
    return load_file(str(run_dir / "weights.safetensors"))


def metrics(run_dir):
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    for r in rows:
        r.pop("seconds")
    return rows


@pytest.mark.slow
@pytest.mark.parametrize("mixup,schedule", [("none", "pebble"), ("beta=8", "mcp")])
def test_learns_true_preferences_through_20_percent_flipped_labels(noisy, tmp_path, mixup, schedule):
    config = rl.TrainConfig(hidden=64, epochs=30, mixup=mixup, schedule=schedule, val_fraction=0.2, seed=3)
    run = rl.train(noisy, config, tmp_path / "run")
    final = json.loads((run / "summary.json").read_text())["final"]
    # the held-out labels are ~80% right; the model must recover the true order better than they do
    assert final["val_acc"] < 0.9
    assert final["val_oracle_acc"] > 0.85
    # and its rewards track the true reward on fresh states of the task
    model = rl.load(run)
    eps = SyntheticSource().episodes(10, seed=99)
    starts = eps.offsets[:-1, None] + np.arange(0, 200 - 25, 25)  # (10, 7) segment starts
    steps = starts.reshape(-1)[:, None] + np.arange(25)
    est = model.predict(eps.obs[steps], eps.act[steps]).sum(-1)
    true = true_reward(eps.obs[steps], eps.act[steps]).sum(-1)
    assert np.corrcoef(est, true)[0, 1] > 0.6


@pytest.mark.slow
def test_same_seed_same_weights_other_seed_other_weights(noisy, tmp_path):
    config = rl.TrainConfig(**SMALL, mixup="beta=8,lambda=per-pair", seed=5)
    a = weights(rl.train(noisy, config, tmp_path / "a"))
    b = weights(rl.train(noisy, config, tmp_path / "b"))
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert (tmp_path / "a" / "weights.safetensors").read_bytes() == (tmp_path / "b" / "weights.safetensors").read_bytes()
    c = weights(rl.train(noisy, rl.TrainConfig(**SMALL, mixup="beta=8,lambda=per-pair", seed=6), tmp_path / "c"))
    assert not np.array_equal(a["weights.0"], c["weights.0"])


class Killed(Exception):
    pass


@pytest.mark.slow
@pytest.mark.parametrize("mixup,schedule", [("beta=8", "mcp"), ("none", "pebble")])
def test_resume_after_a_kill_equals_uninterrupted(noisy, tmp_path, monkeypatch, mixup, schedule):
    config = rl.TrainConfig(**{**SMALL, "epochs": 5}, mixup=mixup, schedule=schedule, seed=1)
    full = rl.train(noisy, config, tmp_path / "full")

    save = runs.save_checkpoint
    calls = []

    def save_then_die(out, checkpoint):
        save(out, checkpoint)
        calls.append(checkpoint["state"]["epoch"])
        if len(calls) == 2:
            runs.append_metrics(out, {"epoch": -1, "seconds": 0})  # a line written after the checkpoint
            raise Killed

    monkeypatch.setattr(runs, "save_checkpoint", save_then_die)
    with pytest.raises(Killed):
        rl.train(noisy, config, tmp_path / "killed")
    killed = tmp_path / "killed"
    assert (killed / "INCOMPLETE").exists() and not (killed / "summary.json").exists()
    with pytest.raises(PrefDataError, match="not finished"):
        rl.load(killed)
    monkeypatch.setattr(runs, "save_checkpoint", save)
    with pytest.raises(PrefDataError, match="--resume"):
        rl.train(noisy, config, killed)
    rl.train(noisy, config, killed, resume=True)
    a, b = weights(full), weights(killed)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert (full / "weights.safetensors").read_bytes() == (killed / "weights.safetensors").read_bytes()
    assert metrics(full) == metrics(killed)
    assert not (killed / "INCOMPLETE").exists()


def test_run_folder_contents_and_load_api(noisy, tmp_path):
    run = rl.train(noisy, rl.TrainConfig(**SMALL, mixup="beta=auto", command="test"), tmp_path / "run")
    info = json.loads((run / "config.json").read_text())
    assert info["dataset"]["sha256"] and info["dataset"]["obs_dim"] == 8
    assert info["mixup"]["beta"] == 8.0  # synthetic domain follows DMControl's default
    assert info["schedule"]["kind"] == "pebble" and info["command"] == "test"
    rows = metrics(run)
    assert [r["epoch"] for r in rows] == list(range(1, len(rows) + 1))
    assert {"train_loss", "train_acc", "val_loss", "val_acc", "val_oracle_acc"} <= rows[-1].keys()
    m = rl.load(run)
    assert (m.obs_dim, m.act_dim, m.config["hidden"]) == (8, 2, 32)
    assert m.dataset["sha256"] == info["dataset"]["sha256"]
    rng = np.random.default_rng(0)
    obs, act = rng.standard_normal((4, 7, 8)), rng.standard_normal((4, 7, 2))
    members = m.predict_members(obs, act)
    assert members.shape == (3, 4, 7) and np.all(np.abs(members) <= 1)
    np.testing.assert_allclose(m.predict(obs, act), members.mean(0), rtol=1e-6)
    o0, a0, o1, a1 = (rng.standard_normal((5, 25, d)) for d in (8, 2, 8, 2))
    pm = m.preference_prob_members(o0, a0, o1, a1)
    assert pm.shape == (3, 5)
    r0, r1 = m.predict_members(o0, a0).sum(-1), m.predict_members(o1, a1).sum(-1)
    np.testing.assert_allclose(pm, 1 / (1 + np.exp(r0 - r1)), rtol=1e-5)
    np.testing.assert_allclose(m.preference_prob(o0, a0, o1, a1), pm.mean(0), rtol=1e-6)
    np.testing.assert_allclose(m.preference_prob(o1, a1, o0, a0), 1 - m.preference_prob(o0, a0, o1, a1), atol=1e-6)


def test_mcp_schedule_runs_ceil_epochs_n_over_batch_iterations(noisy, tmp_path):
    config = rl.TrainConfig(**SMALL, schedule="mcp", mixup="beta=8,mode=mixed-only", val_fraction=0.0)
    run = rl.train(noisy, config, tmp_path / "run")
    n_train = json.loads((run / "config.json").read_text())["split"]["n_train"]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["steps"] == -(-4 * n_train // 64)
    assert metrics(run)[-1]["val_loss"] is None


def test_pebble_early_stop_on_clean_labels(tmp_path):
    data = make_dataset(tmp_path / "clean.h5", 200, "oracle")
    run = rl.train(data, rl.TrainConfig(hidden=64, epochs=200, early_stop_acc=0.9), tmp_path / "run")
    summary = json.loads((run / "summary.json").read_text())
    assert summary["stopped"].startswith("early stop") and summary["epochs"] < 200
    assert summary["final"]["train_acc"] > 0.9


def test_annotator_selection(tmp_path):
    crowd = [Annotator("alice", parse_teacher("oracle")), Annotator("bob", parse_teacher("mistake,eps_mistake=0.5")),
             Annotator("carol", parse_teacher("oracle"))]
    data = make_dataset(tmp_path / "crowd.h5", 100, crowd=crowd)
    from prefdata.format import load
    from reward_learning.batches import read_pairs, split_validation

    with load(data) as ds:
        everyone = read_pairs(ds, "all")
        alice = read_pairs(ds, "alice")
        bob = read_pairs(ds, "1")
        vote = read_pairs(ds, "majority")
        with pytest.raises(PrefDataError, match="dave"):
            read_pairs(ds, "dave")
    assert len(everyone) == 300 and len(alice) == len(bob) == len(vote) == 100
    np.testing.assert_array_equal(alice.label, alice.oracle)
    # two oracles out of three outvote bob on every pair
    np.testing.assert_array_equal(vote.label, alice.label)
    np.testing.assert_array_equal(np.sort(vote.group), np.arange(100))
    # the split keeps every label of one segment pair on one side
    train, val = split_validation(everyone, 0.2, 10_000, np.random.default_rng(0))
    assert not set(train.group) & set(val.group) and len(val) == 60


def test_majority_ties_give_equal_labels():
    from reward_learning.batches import LabelledPairs, majority_vote

    label = np.array([[1, 0], [0, 1], [0.5, 0.5], [0, 1], [0, 1], [1, 0]], np.float32)
    pairs = LabelledPairs(start=np.zeros((6, 2), np.int64), label=label, oracle=label,
                          group=np.array([0, 0, 1, 1, 2, 2]))
    out = majority_vote(pairs)
    np.testing.assert_array_equal(out.label, [[0.5, 0.5], [0, 1], [0.5, 0.5]])


@pytest.mark.parametrize("mixup", ["none", "beta=8,mode=mixed-only", "beta=8,lambda=per-pair"])
def test_batched_ensemble_matches_member_loop(noisy, tmp_path, mixup):
    """The GPU code path (one batched matmul per layer, one backward) run on CPU."""
    base = dict(hidden=32, layers=2, epochs=2, batch=64, mixup=mixup, val_fraction=0.1)
    loop = rl.train(noisy, rl.TrainConfig(**base, ensemble="loop"), tmp_path / "loop")
    batched = rl.train(noisy, rl.TrainConfig(**base, ensemble="batched"), tmp_path / "batched")
    a, b = weights(loop), weights(batched)
    for k in a:
        np.testing.assert_allclose(a[k], b[k], atol=2e-5)
    for x, y in zip(metrics(loop), metrics(batched)):
        assert x["val_loss"] == pytest.approx(y["val_loss"], rel=1e-4)
        assert x["train_acc"] == pytest.approx(y["train_acc"], abs=0.01)


def _plain_member(model, m, x):
    """Member m written with autograd's own ops: what RewardEnsemble.member computed before its
    backward was written out."""
    import torch.nn.functional as F

    h, last = x, len(model.weights) - 1
    for k, (w, b) in enumerate(zip(model.weights, model.biases)):
        h = torch.addmm(b[m], h, w[m])
        h = torch.tanh(h) if k == last else F.leaky_relu(h, 0.01)
    return h.squeeze(-1)


def _member_and_plain(model, x, target):
    """Outputs and gradients of the training path (``model.member``) and of ``_plain_member``."""
    grads = []
    for member in (model.member, lambda m, x: _plain_member(model, m, x)):
        model.zero_grad(set_to_none=True)
        outs = [member(m, x) for m in range(3)]
        sum(((o - target) ** 2).mean() for o in outs).backward()
        grads.append(([o.detach() for o in outs], [p.grad.clone() for p in model.parameters()]))
    return grads


@pytest.mark.parametrize("hidden,layers,rows", [(256, 3, 12800), (32, 2, 640), (64, 1, 100)])
def test_written_out_member_backward_equals_autograd_bit_for_bit(hidden, layers, rows, monkeypatch):
    import reward_learning.model as model_module
    from reward_learning.model import RewardEnsemble

    torch.manual_seed(0)
    model = RewardEnsemble(30, hidden, layers, 3)
    model.reset_parameters(torch.Generator().manual_seed(1))
    x = torch.randn(rows, 30)
    target = torch.randn(rows)
    with torch.no_grad():  # every prediction a tool makes runs the plain path
        assert torch.equal(model.all_members(x), torch.stack([_plain_member(model, m, x) for m in range(3)]))
        fused_is_plain = torch.equal(model.all_members(x, fused=True), model.all_members(x))
    with monkeypatch.context() as patch:  # the written-out backward alone, on every CPU: autograd's own
        patch.setattr(model_module, "FUSED", False)
        (out_a, grad_a), (out_b, grad_b) = _member_and_plain(model, x, target)
        assert all(torch.equal(a, b) for a, b in zip(out_a, out_b))
        assert all(torch.equal(a, b) for a, b in zip(grad_a, grad_b))
    (out_a, grad_a), (out_b, grad_b) = _member_and_plain(model, x, target)  # with oneDNN's fused forward
    if fused_is_plain:  # the Intel Xeon of docs/reward_learning.md: the whole training step, bit for bit
        assert all(torch.equal(a, b) for a, b in zip(out_a, out_b))
        assert all(torch.equal(a, b) for a, b in zip(grad_a, grad_b))
    else:  # CPUs where oneDNN's kernel and addmm's sum in another order (the AMD EPYC there): last bits
        for a, b in zip(out_a, out_b):
            torch.testing.assert_close(a, b, rtol=0, atol=1e-6)
        for a, b in zip(grad_a, grad_b):
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_metrics_every_k_epochs_keeps_the_weights_and_measures_the_last_epoch(noisy, tmp_path):
    every = rl.train(noisy, rl.TrainConfig(**{**SMALL, "epochs": 5}, metrics_every=2), tmp_path / "every2")
    each = rl.train(noisy, rl.TrainConfig(**{**SMALL, "epochs": 5}), tmp_path / "every1")
    a, b = weights(every), weights(each)
    assert all(np.array_equal(a[k], b[k]) for k in b)
    rows_every, rows_each = metrics(every), metrics(each)
    assert [r["epoch"] for r in rows_every] == [1, 2, 3, 4, 5]
    for r, full in zip(rows_every, rows_each):
        measured = r["epoch"] % 2 == 0 or r["epoch"] == 5
        for key in ("val_loss", "val_acc", "memorized_frac", "train_acc_clean"):
            assert (r[key] == full[key]) if measured else r[key] is None, (r["epoch"], key)
        assert r["train_loss"] == full["train_loss"]


def test_memorisation_looks_at_every_corrupted_pair(noisy, tmp_path, monkeypatch):
    from reward_learning import trainer as trainer_module

    run = rl.train(noisy, rl.TrainConfig(**SMALL), tmp_path / "all")
    monkeypatch.setattr(trainer_module, "MEMO_CLEAN_PAIRS", 50)
    few = rl.train(noisy, rl.TrainConfig(**SMALL), tmp_path / "few")
    full, sub = metrics(run), metrics(few)
    assert [r["memorized_frac"] for r in full] == [r["memorized_frac"] for r in sub]
    assert all(0 < r["memorized_frac"] < 1 for r in full)
    assert [r["train_acc_clean"] for r in full] != [r["train_acc_clean"] for r in sub]


def test_run_settings_are_restored_afterwards():
    """A run turns on deterministic algorithms and turns off their NaN fill of new memory (a cost,
    not a check any kernel needs), then gives the caller's settings back."""
    from reward_learning.trainer import torch_settings

    before = (torch.get_num_threads(), torch.are_deterministic_algorithms_enabled(),
              torch.utils.deterministic.fill_uninitialized_memory)
    with torch_settings(1, torch.device("cpu")):
        assert torch.are_deterministic_algorithms_enabled()
        assert torch.utils.deterministic.fill_uninitialized_memory is False
        assert torch.get_num_threads() == 1
    assert (torch.get_num_threads(), torch.are_deterministic_algorithms_enabled(),
            torch.utils.deterministic.fill_uninitialized_memory) == before
