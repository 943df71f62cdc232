"""SURF: pseudo-labels above tau only, crops of equal length inside their episodes, MCP + SURF mixing
the labelled batch only, spec parsing, and a same-seed-twice training run."""

import dataclasses
import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

import prefdata
from prefdata.common.errors import PrefDataError
from prefdata.generate import GenerateConfig, generate
from prefdata.synthetic import SyntheticSource
from prefdata.teachers import Annotator, parse_teacher
from reward_learning.cli import main as reward_train
from reward_learning.methods.base import TrainingView
from reward_learning.methods.surf import Surf, SurfSpec, crop_mask, draw_crops, draw_unlabelled, parse_surf, pseudo_labels
from reward_learning.mixup import MixupSpec
from reward_learning.trainer import TrainConfig, member_loss, train
from tests.conftest import train_killed


def long_segment_dataset(path, H=40, n=120, seed=0):
    params = parse_teacher("mistake")
    config = GenerateConfig(n_pairs=n, annotators=[Annotator(params.name, params)], segment_length=H,
                            n_pool_episodes=6, n_heldout=2, seed=seed)
    return generate(SyntheticSource(episode_length=90), config, path)


def logits_for(prob_second):
    """Logits (N, 2) whose softmax gives P(second) = prob_second."""
    p = torch.tensor(prob_second, dtype=torch.float64)
    return torch.stack([torch.zeros_like(p), torch.log(p / (1 - p))], dim=-1)


def surf_loss(forward, x, y, crops, xu, crops_u, spec, mixup, lam, perm):
    """The trainer's loss of one member under --method surf, on given segments; returns (loss,
    pseudo-labelled count)."""
    method = Surf({}, "surf")
    method.surf = spec
    method.bind(TrainingView(label=torch.zeros(0, 2), corrupted=None, train_logits=torch.zeros, val_label=torch.zeros(0, 2),
                             val_logits=torch.zeros, rng=np.random.default_rng(0), device=torch.device("cpu"),
                             gather=lambda segments: segments,  # the draws carry the segments themselves
                             segment_length=int(x.shape[-2])))
    idx = torch.zeros(y.shape[:-1], dtype=torch.int64)
    loss, _ = member_loss(method, mixup.mode, forward, forward, idx, x, y, lam, perm, (crops, xu, crops_u))
    return loss, method.pseudo[0]


# ------------------------------------------------------------------------------------ pseudo-labels

def test_pseudo_labels_only_at_or_above_tau():
    logits = logits_for([0.995, 0.5, 0.985, 0.0005, 0.9899, 0.2])
    target, keep = pseudo_labels(logits, tau=0.99)
    assert keep.tolist() == [True, False, False, True, False, False]
    assert target.tolist() == [[0, 1], [0, 0], [0, 0], [1, 0], [0, 0], [0, 0]]
    _, keep_strict = pseudo_labels(logits, tau=0.999)
    assert keep_strict.tolist() == [False, False, False, True, False, False]


def test_unconfident_unlabelled_pairs_add_no_loss():
    """With every unlabelled pair below tau, SURF's loss is the labelled loss alone; one confident
    pair makes it larger (it is trained on the cropped view, which differs from the full one)."""
    H, D = 6, 1
    w = torch.nn.Parameter(torch.tensor(1.0))

    def forward(rows):  # per-step reward = w * feature
        return w * rows[..., 0]

    x = torch.zeros(2, 2, H, D)
    x[0, 1] = 1.0  # pair 0: second segment better
    x[1, 0] = 1.0  # pair 1: first segment better
    y = torch.tensor([[0.0, 1.0], [1.0, 0.0]])
    crops = torch.tensor([[H, 0, 0], [H, 0, 0]])
    xu = torch.full((3, 2, H, D), 0.01)
    xu[:, 1] += 0.001  # nearly equal segments: P close to 0.5
    crops_u = torch.tensor([[3, 0, 3]] * 3)
    spec = SurfSpec(tau=0.99, crop=(3, H))
    loss, kept = surf_loss(forward, x, y, crops, xu, crops_u, spec, MixupSpec(), None, None)
    labelled_only = torch.nn.functional.softplus(-w * H) * 1.0  # -log sigmoid(w H) for each pair
    assert kept == 0
    assert torch.allclose(loss, labelled_only)
    xu[0, 1] = 2.0  # now confidently the second segment
    loss2, kept2 = surf_loss(forward, x, y, crops, xu, crops_u, spec, MixupSpec(), None, None)
    assert kept2 == 1 and loss2.item() > loss.item()


# ------------------------------------------------------------------------------------------ cropping

def test_crops_same_length_within_pair_and_inside_stored_segment(rng):
    H, crop = 60, (45, 55)
    crops = draw_crops(rng, 5000, H, crop)
    length, off = crops[:, 0], crops[:, 1:]
    assert length.min() == 45 and length.max() == 55
    assert off.min() >= 0 and np.all(off + length[:, None] <= H)
    assert np.mean(off[:, 0] != off[:, 1]) > 0.5  # offsets are drawn independently
    mask = crop_mask(torch.from_numpy(crops), H).numpy()  # (N, 2, H)
    assert np.array_equal(mask[:, 0].sum(-1), length) and np.array_equal(mask[:, 1].sum(-1), length)
    first = mask.argmax(-1)
    assert np.array_equal(first, off)
    assert np.all(np.diff(mask, axis=-1).clip(max=0).sum(-1) >= -1)  # one contiguous run of ones


def test_crops_of_labelled_and_unlabelled_pairs_stay_in_their_episodes(tmp_path, rng):
    path = long_segment_dataset(tmp_path / "d.h5", H=40)
    with prefdata.load(path) as ds:
        H, pool = ds.segment_length, ds.pool
        episode, start = ds.segment_index
        labelled = pool.segment_steps(episode, start, 1)[:, 0][ds.table.seg]  # (N, 2) flat first steps
        unlabelled = draw_unlabelled(rng, pool.offsets, 500, H)
        for first in (labelled, unlabelled):
            crops = draw_crops(rng, len(first), H, (25, 35))
            mask = crop_mask(torch.from_numpy(crops), H).numpy().astype(bool)  # (N, 2, H)
            steps = first[:, :, None] + np.arange(H)  # (N, 2, H) flat pool steps of the stored segments
            kept_steps = np.where(mask, steps, -1)
            ep_of_first = np.searchsorted(pool.offsets, first, side="right") - 1  # (N, 2)
            ep_of_step = np.searchsorted(pool.offsets, np.where(mask, steps, first[:, :, None]), side="right") - 1
            assert np.all(ep_of_step == ep_of_first[:, :, None])
            assert np.all((kept_steps >= 0).sum(-1)[:, 0] == (kept_steps >= 0).sum(-1)[:, 1])
            assert steps.max() < pool.n_steps


def test_unlabelled_pairs_are_uniform_over_the_pool(rng):
    offsets = np.array([0, 100, 150, 400])  # episodes of 100, 50 and 250 steps
    first = draw_unlabelled(rng, offsets, 6000, 40)
    ep = np.searchsorted(offsets, first, side="right") - 1
    assert np.all(first + 40 <= offsets[ep + 1])
    share = np.bincount(ep.ravel(), minlength=3) / ep.size
    assert np.allclose(share, 1 / 3, atol=0.02)  # an episode uniformly, as B-Pref's segment sampling


# ---------------------------------------------------------------------------------------- MCP + SURF

def test_mcp_surf_mixes_the_labelled_batch_only():
    """The network sees [labelled, mixed labelled, unlabelled]; the unlabelled rows are untouched."""
    g = torch.Generator().manual_seed(0)
    B, U, H, D = 4, 8, 5, 3
    x, xu = torch.randn(B, 2, H, D, generator=g), torch.randn(U, 2, H, D, generator=g)
    y = torch.tensor([[0.0, 1.0], [1.0, 0.0], [0.5, 0.5], [0.0, 1.0]])
    lam, perm = torch.tensor([0.3]), torch.tensor([2, 0, 3, 1])
    seen = []

    def forward(rows):
        seen.append(rows.detach().clone())
        return rows.sum(-1) * 0.01

    spec = SurfSpec(tau=0.99, crop=(3, 5))
    crops = torch.from_numpy(draw_crops(np.random.default_rng(1), 2 * B, H, spec.crop))
    crops_u = torch.from_numpy(draw_crops(np.random.default_rng(2), U, H, spec.crop))
    surf_loss(forward, x, y, crops, xu, crops_u, spec, MixupSpec(enabled=True, beta=8.0), lam, perm)
    rows = seen[0].reshape(2 * B + U, 2, H, D)
    assert torch.equal(rows[:B], x)
    assert torch.allclose(rows[B:2 * B], 0.3 * x + 0.7 * x[perm])
    assert torch.equal(rows[2 * B:], xu)


# -------------------------------------------------------------------------------------- spec parsing

def test_spec_defaults_follow_table_3():
    assert SurfSpec().resolve("walker", 60) == SurfSpec(mu=4, tau=0.99, crop=(45, 55), weight=1.0)
    assert SurfSpec().resolve("door-open", 35).crop == (20, 30)
    for env in ("cheetah", "window-open", "sweep-into"):
        assert SurfSpec().resolve(env, 60).tau == 0.999
    assert parse_surf("mu=2,tau=0.95,crop=10-20,weight=0.5") == SurfSpec(2, 0.95, (10, 20), 0.5)
    spec = parse_surf("mu=3")
    assert parse_surf(spec.to_spec()) == spec


@pytest.mark.parametrize("text,needle", [("mu=0", "mu"), ("tau=1.5", "tau"), ("crop=30", "crop"),
                                         ("crop=20-10", "crop"), ("foo=1", "unknown"), ("mu", "key=value")])
def test_bad_specs_are_clear_errors(text, needle):
    with pytest.raises(PrefDataError, match=needle):
        parse_surf(text)


def test_crop_must_fit_the_stored_segments():
    with pytest.raises(PrefDataError, match="too short"):
        SurfSpec().resolve("walker", 12)
    with pytest.raises(PrefDataError, match="longer than"):
        SurfSpec(crop=(20, 30)).resolve("walker", 25)


# ------------------------------------------------------------------------------------------ training

def tiny(method="surf,mu=2,crop=25-35", mixup="none", seed=0, **kw):
    return TrainConfig(hidden=16, layers=2, batch=16, epochs=2, schedule="mcp", method=method, mixup=mixup,
                       seed=seed, **kw)


def test_surf_run_is_deterministic_and_records_its_settings(tmp_path):
    path = long_segment_dataset(tmp_path / "d.h5")
    a = train(path, tiny(mixup="beta=8"), tmp_path / "a")
    b = train(path, tiny(mixup="beta=8"), tmp_path / "b")
    wa, wb = load_file(a / "weights.safetensors"), load_file(b / "weights.safetensors")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    plain = load_file(train(path, tiny(method="pebble", mixup="beta=8"), tmp_path / "c") / "weights.safetensors")
    assert not all(torch.equal(wa[k], plain[k]) for k in wa)
    batched = load_file(train(path, tiny(mixup="beta=8", ensemble="batched"), tmp_path / "d") / "weights.safetensors")
    assert all(torch.allclose(wa[k], batched[k], atol=1e-5) for k in wa)  # same draws, same gradients
    config = json.loads((a / "config.json").read_text())
    assert config["surf"]["crop"] == [25, 35] and config["surf"]["tau"] == 0.99  # synthetic: 'Others'
    metrics = [json.loads(line) for line in (a / "metrics.jsonl").read_text().splitlines()]
    assert all(0.0 <= m["pseudo_label_rate"] <= 1.0 for m in metrics)


def test_cli_rejects_bad_method_and_short_segments(tmp_path, capsys):
    path = long_segment_dataset(tmp_path / "d.h5", H=12)
    assert reward_train([str(path), "--out", str(tmp_path / "r"), "--method", "surf"]) == 2
    assert "too short" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
    assert reward_train([str(path), "--out", str(tmp_path / "r"), "--method", "bogus"]) == 2
    assert "unknown method 'bogus'" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_surf_settings_come_from_method_only(tmp_path, capsys):
    path = long_segment_dataset(tmp_path / "d.h5")
    code = reward_train([str(path), "--out", str(tmp_path / "r"), "--method", "surf", "--surf", "mu=2,crop=25-35"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "--method surf,mu=2,crop=25-35" in err
    assert not (tmp_path / "r").exists()
    assert "surf" not in {f.name for f in dataclasses.fields(TrainConfig)}


def test_a_killed_surf_run_resumes_to_the_uninterrupted_result(tmp_path, monkeypatch):
    """The crops and unlabelled pairs come from the checkpointed 'surf' stream."""
    path = long_segment_dataset(tmp_path / "d.h5")
    config = TrainConfig(hidden=16, layers=2, batch=16, epochs=4, schedule="pebble", early_stop_acc=0.999,
                         method="surf,mu=2,crop=25-35", seed=3)
    full = load_file(train(path, config, tmp_path / "full") / "weights.safetensors")
    train_killed(path, config, tmp_path / "killed", 2, monkeypatch)
    resumed = load_file(train(path, config, tmp_path / "killed", resume=True) / "weights.safetensors")
    assert all(torch.equal(full[k], resumed[k]) for k in full)
