"""The robust reward learners (reward_learning.methods): what defines each, on hand-made batches and
synthetic data, their memorisation metrics, and the ways every one of them is run."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from prefdata.common.errors import PrefDataError
from reward_learning.losses import pair_cross_entropy
from reward_learning.methods import METHODS, parse_method
from reward_learning.methods.base import TrainingView
from reward_learning.methods.forward import estimate_flip_rate
from reward_learning.methods.rime import Rime
from reward_learning.mixup import parse_mixup
from reward_learning.trainer import TrainConfig, train
from tests.conftest import make_dataset, train_killed

Y = torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
LOGITS = torch.tensor([[2.0, -1.0], [0.3, 0.1], [-4.0, 5.0]])
IDX = torch.arange(3)


def view(**fields) -> TrainingView:
    """A method's view of a run with nothing in it but ``fields``."""
    nothing = torch.zeros(0, 2)
    defaults = dict(label=nothing, corrupted=None, train_logits=lambda: nothing[None], val_label=nothing,
                    val_logits=lambda: nothing[None], rng=np.random.default_rng(0), device=torch.device("cpu"),
                    gather=lambda start: start, segment_length=1)
    return TrainingView(**{**defaults, **fields})


def method(spec: str, **fields):
    m = parse_method(spec)
    m.bind(view(**fields))
    return m


# ------------------------------------------------------------------------ what defines each method

def test_smoothing_targets_are_exactly_one_minus_alpha_and_alpha():
    assert torch.equal(method("smooth,alpha=0.25").targets(IDX, Y),
                       torch.tensor([[0.75, 0.25], [0.25, 0.75], [0.5, 0.5]]))
    assert method("smooth").alpha == 0.05


def test_gce_is_mae_at_q_one_and_tends_to_cross_entropy():
    p = torch.softmax(LOGITS, -1)
    mae = (Y * (1 - p)).sum(-1)
    assert torch.allclose(method("gce,q=1").pair_loss(LOGITS, Y), mae, atol=1e-7)
    ce = pair_cross_entropy(LOGITS, Y)
    gaps = [(method(f"gce,q={q}").pair_loss(LOGITS, Y) - ce).abs().max().item() for q in (1e-2, 1e-3, 1e-4)]
    # (1 - p^q) / q = -log p - q log(p)^2 / 2 + O(q^2): the gap shrinks in proportion to q
    bound = (Y * torch.log(p) ** 2).sum(-1).max().item()
    assert all(g <= q * bound for g, q in zip(gaps, (1e-2, 1e-3, 1e-4)))
    assert gaps[0] > gaps[1] > gaps[2]


def test_sce_reverse_term_is_four_times_the_wrong_probability():
    p = torch.softmax(LOGITS[:2], -1)
    hard = Y[:2]
    expected = 0.1 * pair_cross_entropy(LOGITS[:2], hard) + 1.0 * 4.0 * (hard * (1 - p)).sum(-1)
    assert torch.allclose(method("sce").pair_loss(LOGITS[:2], hard), expected, atol=1e-6)


def test_forward_correction_limits_and_noise_rate_estimate():
    ce = pair_cross_entropy(LOGITS, Y)
    assert torch.equal(method("forward,eps=0").pair_loss(LOGITS, Y), ce)
    half = method("forward,eps=0.4999999").pair_loss(LOGITS, Y)
    assert torch.allclose(half, torch.full((3,), math.log(2)), atol=1e-5)  # E = 1/2: labels say nothing
    # a model sure of the clean preference, 150 of 1000 labels flipped: the likelihood peaks at 0.15
    rng = np.random.default_rng(0)
    second = rng.random(1000) < 0.5
    flipped = np.zeros(1000, bool)
    flipped[rng.choice(1000, 150, replace=False)] = True
    label = torch.from_numpy(np.stack([second == flipped, second != flipped], 1).astype(np.float32))
    p = torch.from_numpy(np.where(second, 0.999, 0.001).astype(np.float32))
    assert abs(estimate_flip_rate(p, label) - 0.15) <= 0.005


def test_coteach_keeps_the_peers_smallest_loss_pairs_on_a_falling_schedule():
    m = method("coteach,forget=0.5,warmup=4")
    state = {}
    shares = []
    for _ in range(6):
        m.start_epoch(0, state)
        shares.append(m.keep)
        m.end_epoch({}, state)
    assert shares == [1.0, 0.875, 0.75, 0.625, 0.5, 0.5]
    m.start_epoch(0, {"epochs": 4})  # keep half
    x = torch.zeros(4, 2, 3, 1)
    x[:, 1, :, 0] = torch.tensor([3.0, -2.0, 1.0, -0.5])[:, None]  # second segment's per-step reward
    y = torch.tensor([[0.0, 1.0]] * 4)  # every label: second preferred
    w = m.weights(torch.arange(4), x, y, lambda rows: rows[..., 0])  # the peer reads the feature as reward
    assert w.tolist() == [1.0, 0.0, 1.0, 0.0]  # the two pairs the peer agrees with most


def test_rime_trusts_under_the_lower_bound_flips_over_the_upper_and_drops_the_rest():
    p_second = torch.tensor([0.9, 0.4, 0.0004, 0.6])
    logits = torch.stack([torch.zeros(4), torch.log(p_second / (1 - p_second))], -1)[None]  # (M=1, N, 2)
    label = torch.tensor([[0.0, 1.0]] * 4)
    corrupted = torch.tensor([False, False, True, True])
    m = Rime({"alpha": "0.5", "beta_max": "3", "beta_min": "1", "decay": "30", "tau": "0.001"}, "rime")
    m.bind(view(label=label, corrupted=corrupted, train_logits=lambda: logits))
    kl = -torch.log(p_second)  # [0.105, 0.916, 7.82, 0.511]
    state = {"kl_max": 2.0, "kl_var": 0.1, "epochs": 30}  # lower bound -ln 2 + 1 + 0.1 = 0.407
    assert math.isclose(m.lower_bound(state), -math.log(2.0 + 1e-8) + 1.0 + 0.1)
    m.start_epoch(0, state)
    assert m.trust.tolist() == [True, False, False, False] and m.flip.tolist() == [False, False, True, False]
    assert torch.equal(m.targets(torch.arange(4), label)[2], torch.tensor([1.0, 0.0]))
    assert m.weights(torch.arange(4), None, label, None).tolist() == [1.0, 0.0, 1.0, 0.0]
    assert math.isclose(state["kl_max"], 0.9 * 2.0 + 0.1 * float(kl[0]), rel_tol=1e-6)
    out = {}
    m.end_epoch(out, state)
    # set aside: pairs 1, 2, 3; corrupted among them: 2 and 3
    assert out == pytest.approx({"kept_frac": 0.25, "flipped_frac": 0.25, "filter_precision": 2 / 3,
                                 "filter_recall": 1.0})
    # no trusted history yet: the first lower bound trusts every pair the upper bound does not flip
    assert Rime({}, "rime").lower_bound({}) > 18


@pytest.mark.parametrize("spec, needle", [
    ("bogus", "unknown method 'bogus'"), ("smooth,alpha=0.7", "alpha must lie in [0, 0.5)"),
    ("gce,q=0", "q must lie in (0, 1]"), ("gce,p=1", "unknown option 'p'"), ("coteach,warmup=0", "warmup"),
    ("forward,eps=x", "eps must be a number"), ("alpha=1", "names no method"), ("rime,tau=2", "tau"),
    ("smooth,gce", "more than one method name"), ("smooth,alpha=0.1,alpha=0.2", "given twice"),
])
def test_bad_method_specs_are_one_clear_line(spec, needle):
    with pytest.raises(PrefDataError, match=None) as e:
        TrainConfig(method=spec)
    assert needle in str(e.value) and "\n" not in str(e.value)


# ------------------------------------------------------------------------------- memorisation

@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    """150 queries, 30% of the labels flipped by the B-Pref mistake teacher."""
    return make_dataset(tmp_path_factory.mktemp("noisy") / "noisy.h5", teacher="mistake,eps_mistake=0.3", n=150)


def final(run: Path) -> dict:
    return json.loads((run / "metrics.jsonl").read_text().splitlines()[-1])


@pytest.mark.slow
def test_coteach_and_rime_memorise_far_less_than_pebble(noisy, tmp_path):
    """60 nominal epochs of 64-pair batches (mcp schedule, no early stop) with a network big enough to
    fit 135 pairs: PEBBLE ends agreeing with 0.56 of the corrupted training labels (measured), co-teaching
    with 0.23 and RIME with 0.13; the test asks for a margin of 0.2, two thirds of the smaller measured gap."""
    runs = {}
    for spec in ("pebble", "coteach,forget=0.3", "rime"):
        config = TrainConfig(hidden=64, layers=3, batch=64, epochs=60, lr=1e-3, schedule="mcp", method=spec, seed=0)
        runs[spec] = final(train(noisy, config, tmp_path / spec.split(",")[0]))
    pebble = runs["pebble"]["memorized_frac"]
    assert pebble > 0.5
    for spec in ("coteach,forget=0.3", "rime"):
        assert runs[spec]["memorized_frac"] < pebble - 0.2, (spec, runs[spec]["memorized_frac"], pebble)
        assert runs[spec]["filter_precision"] > 0.5 and runs[spec]["filter_recall"] > 0.5
    assert all(0 <= r["val_conf"] <= 1 and 0 <= r["train_acc_clean"] <= 1 for r in runs.values())


@pytest.mark.slow
def test_memorisation_keys_are_null_without_corrupted_flags(tmp_path):
    from prefdata.importers import import_dataset
    from tests.import_builders import write_ipl

    write_ipl(tmp_path / "ipl.npz", 60, 5)
    data = import_dataset("ipl", [str(tmp_path / "ipl.npz")], tmp_path / "ipl.h5")
    row = final(train(data, TrainConfig(hidden=8, layers=1, epochs=1, method="coteach"), tmp_path / "run"))
    for key in ("memorized_frac", "train_acc_clean", "filter_precision", "filter_recall"):
        assert key in row and row[key] is None
    assert row["kept_frac"] == 1.0 and row["flipped_frac"] == 0.0


# ------------------------------------------------------------------------------ running them

def cli(*argv, cwd):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).parents[1]), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "reward_learning.cli", *argv], cwd=cwd, env=env,
                          capture_output=True, text=True)


@pytest.mark.slow
@pytest.mark.parametrize("spec", sorted(METHODS))
def test_every_method_trains_from_the_cli_with_mcp_on_top(spec, tmp_path, monkeypatch, capsys):
    """Each learner through reward-train's command line. Two of them (PEBBLE and SURF, whose spec has
    its own syntax) in a process of their own as a user runs it; the others through the same parser
    and command in this process, which costs them the interpreter's and torch's start-up, not a check."""
    make_dataset(tmp_path / "d.h5", teacher="mistake,eps_mistake=0.3", n=80)
    args = ["d.h5", "--out", "run", "--method", "surf,mu=1,crop=5-15" if spec == "surf" else spec, "--hidden", "8",
            "--layers", "1", "--epochs", "2", "--mixup", "beta=8", "--json"]
    if spec in ("pebble", "surf"):
        proc = cli(*args, cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
        out = proc.stdout
    else:
        from reward_learning.cli import main

        monkeypatch.chdir(tmp_path)
        assert main(args) == 0
        out = capsys.readouterr().out
    assert json.loads(out)["done"] is True
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["method"]["name"] == spec


@pytest.mark.parametrize("spec", ["coteach", "rime,decay=2", "forward,eps=auto"])
def test_stateful_methods_train_twice_to_the_same_weights(spec, noisy, tmp_path):
    config = TrainConfig(hidden=8, layers=1, batch=32, epochs=3, method=spec, mixup="beta=8,adapt=calibration")
    a, b = (train(noisy, config, tmp_path / name) for name in ("a", "b"))
    assert (a / "weights.safetensors").read_bytes() == (b / "weights.safetensors").read_bytes()


def test_a_killed_rime_run_resumes_to_the_uninterrupted_result(noisy, tmp_path, monkeypatch):
    """RIME's running KL statistics and the adaptive beta live in the checkpoint."""
    config = TrainConfig(hidden=8, layers=1, batch=32, epochs=4, method="rime,decay=2", mixup="beta=8,adapt=calibration")
    full = (train(noisy, config, tmp_path / "full") / "weights.safetensors").read_bytes()
    train_killed(noisy, config, tmp_path / "killed", 2, monkeypatch)
    assert (train(noisy, config, tmp_path / "killed", resume=True) / "weights.safetensors").read_bytes() == full


def test_mixup_spec_takes_mcp_with_overrides_and_adaptive_beta():
    spec = parse_mixup("mcp,adapt=calibration")
    assert spec.enabled and spec.beta is None and spec.adapt == "calibration"
    assert parse_mixup(spec.to_spec()) == spec
    s = parse_mixup("beta=8,adapt=calibration")
    assert s.adapted_beta(8.0, 0.9, 0.7) == 16.0  # overconfident: ratio 2, more mixing
    assert s.adapted_beta(8.0, 0.6, 0.8) == 8.0 / 2  # underconfident: ratio 1/3, clipped to 1/2
    assert s.adapted_beta(8.0 * 64, 0.9, 0.7) == 8.0 * 64  # never beyond 64x the given beta
    assert s.adapted_beta(8.0, 0.9, 0.5) == 8.0  # accuracy at chance: the ratio means nothing


# ------------------------------------------------------------------ divergence, snapshots, reward-eval

def test_a_diverging_run_stops_with_one_line_and_no_weights(tmp_path):
    make_dataset(tmp_path / "d.h5", n=60)
    proc = cli("d.h5", "--out", "run", "--lr", "1e30", "--hidden", "8", "--layers", "1", "--epochs", "5", "--json",
               cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "diverged" in lines[0] and "--lr" in lines[0], proc.stderr
    run = tmp_path / "run"
    assert not (run / "weights.safetensors").exists() and not (run / "summary.json").exists()
    assert (run / "INCOMPLETE").exists()
    for line in (run / "metrics.jsonl").read_text().splitlines():  # only the epochs that stayed finite
        assert math.isfinite(json.loads(line)["train_loss"])


@pytest.mark.slow
def test_snapshots_every_k_epochs_and_reward_eval_of_one(tmp_path):
    make_dataset(tmp_path / "d.h5", n=60)
    proc = cli("d.h5", "--out", "run", "--hidden", "8", "--layers", "1", "--epochs", "5", "--schedule", "mcp", "--batch", "16",
               "--save-every", "2", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    snaps = sorted(p.name for p in (tmp_path / "run" / "snapshots").iterdir())
    assert snaps == ["epoch-0002.safetensors", "epoch-0004.safetensors"]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).parents[1]), os.environ.get("PYTHONPATH", "")]))

    def reward_eval(*extra):
        return subprocess.run([sys.executable, "-m", "eval.cli", "run", "--dataset", "d.h5", "--pairs", "200",
                               "--json", *extra], cwd=tmp_path, env=env, capture_output=True, text=True)

    final_, second = reward_eval(), reward_eval("--epoch", "2")
    assert final_.returncode == 0 and second.returncode == 0, final_.stderr + second.stderr
    a, b = json.loads(final_.stdout), json.loads(second.stdout)
    assert a["epoch"] is None and b["epoch"] == 2
    assert 0.0 <= a["epic"] <= 1.0 and 0.0 <= b["epic"] <= 1.0 and a["epic"] != b["epic"]
    missing = reward_eval("--epoch", "3")
    assert missing.returncode == 2 and "no snapshot of epoch 3 (kept: 2, 4)" in missing.stderr


# ------------------------------------------------------------------------ online reward updates

@pytest.mark.parametrize("spec", sorted(set(METHODS) - {"forward"}) + ["forward,eps=0.2"])
def test_every_method_drives_the_online_reward_update(spec):
    """pebble-finetune's sessions run the trainer with the method; its state carries over sessions."""
    from reward_learning.mixup import MixupSpec
    from reward_learning.online.reward_update import LearnedReward

    rng = np.random.default_rng(0)
    obs, act = rng.standard_normal((400, 3)).astype(np.float32), rng.standard_normal((400, 1)).astype(np.float32)
    start = rng.integers(0, 400 - 20, size=(40, 2))
    label = np.eye(2, dtype=np.float32)[rng.integers(2, size=40)]
    method = "surf,mu=1,crop=5-15" if spec == "surf" else spec
    config = TrainConfig(hidden=8, layers=1, epochs=2, batch=16, schedule="mcp", method=method, val_fraction=0)
    reward = LearnedReward.fresh(3, 1, config, MixupSpec(), np.random.SeedSequence(0))
    before = {k: v.clone() for k, v in reward.ensemble.state_dict().items()}
    for _ in range(2):
        reward.update(obs, act, start, label, 20)
    assert any(not torch.equal(before[k], v) for k, v in reward.ensemble.state_dict().items())
    if spec in ("coteach", "rime"):
        assert reward.method_state["epochs"] == sum(u["epochs"] for u in reward.updates)
    assert reward.state_dict()["method_state"] == reward.method_state


def test_pebble_finetune_takes_reward_method_and_refuses_what_needs_validation():
    from reward_learning.online.cli import build_parser
    from reward_learning.online.finetune import FinetuneConfig

    args = build_parser().parse_args(["--env", "walker", "--reward-method", "rime,tau=0.01", "--out", "x"])
    assert args.reward_method == "rime,tau=0.01"
    with pytest.raises(PrefDataError, match="validation split"):
        FinetuneConfig(env="walker", reward_method="forward,eps=auto")
    with pytest.raises(PrefDataError, match="unknown method"):
        FinetuneConfig(env="walker", reward_method="mrn")


SWEEP = """
[sweep]
name = "methods"

[[datasets]]
env = "synthetic"
n = 64
episodes = 3
heldout = 4
segment_length = 8
env_options = { obs_dim = 4, episode_length = 40 }

[grid]
teacher = ["mistake,eps_mistake=0.3"]
method = ["pebble", "coteach,forget=0.3"]
seed = [0]

[train]
hidden = 8
layers = 1
members = 2
epochs = 2
batch = 32

[eval]
n_pairs = 100
"""


@pytest.mark.slow
def test_method_is_a_sweep_axis(tmp_path):
    from bench.grid import read_grid
    from bench.run import run_sweep

    (tmp_path / "grid.toml").write_text(SWEEP)
    grid = read_grid(tmp_path / "grid.toml", out=tmp_path / "out")
    records = run_sweep(grid, engine="local", workers=1)
    assert [r["status"] for r in records.values()] == ["done"] * 2
    table = json.loads((grid.out / "table.json").read_text())
    assert {g["method"] for g in table["compare"]["groups"]} == {"method=pebble", "method=coteach,forget=0.3"}
    for row in table["rows"]:
        assert 0 <= row["metrics"]["epic"] <= 1
