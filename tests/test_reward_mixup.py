"""MCP mixup (paper Eq. 5-7) on hand-made batches, and the --mixup spec grammar."""

import numpy as np
import pytest
import torch

from prefdata.common.errors import PrefDataError
from reward_learning.mixup import MixupSpec, draw_mixing, mix_pairs, parse_mixup


def hand_batch():
    # 3 pairs, H = 2 steps, D = 2 features: x[i, s, t, d] = 1000 i + 100 s + 10 t + d (s: the side)
    i, s, t, d = np.meshgrid(np.arange(3), np.arange(2), np.arange(2), np.arange(2), indexing="ij")
    x = (1000 * i + 100 * s + 10 * t + d).astype(np.float32)
    y = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]], dtype=np.float32)
    return x, y


def test_mix_equals_equations_5_to_7_per_batch_lambda():
    x, y = hand_batch()
    perm = np.array([2, 0, 1])
    lam = 0.25
    x_mix, y_mix = mix_pairs(torch.from_numpy(x), torch.from_numpy(y), torch.tensor([lam]), torch.from_numpy(perm))
    for i, j in enumerate(perm):
        for seg in (0, 1):  # Eq. 6: both segments, Eq. 5: every step, obs and act alike
            for step in range(2):
                expected = lam * x[i, seg, step] + (1 - lam) * x[j, seg, step]
                np.testing.assert_array_equal(x_mix[i, seg, step].numpy(), expected)
        np.testing.assert_array_equal(y_mix[i].numpy(), lam * y[i] + (1 - lam) * y[j])  # Eq. 7
    # a concrete value, computed by hand: pair 0 mixed with pair 2, segment 1, step 1, feature 1
    assert x_mix[0, 1, 1, 1].item() == pytest.approx(0.25 * 111 + 0.75 * 2111)
    assert y_mix[2].tolist() == pytest.approx([0.25 * 0.5 + 0.75 * 0.0, 0.25 * 0.5 + 0.75 * 1.0])


def test_mix_per_pair_lambda_and_member_dims():
    x, y = hand_batch()
    xs = torch.from_numpy(np.stack([x, -x]))  # (M=2, B, 2, H, D)
    ys = torch.from_numpy(np.stack([y, y[::-1].copy()]))
    perm = torch.tensor([[1, 2, 0], [0, 2, 1]])
    lam = torch.tensor([[0.1, 0.5, 0.9], [1.0, 0.0, 0.3]])
    x_mix, y_mix = mix_pairs(xs, ys, lam, perm)
    for m in range(2):
        for i in range(3):
            j, a = perm[m, i].item(), lam[m, i].item()
            np.testing.assert_allclose(x_mix[m, i].numpy(), a * xs[m, i].numpy() + (1 - a) * xs[m, j].numpy(), rtol=1e-6)
            np.testing.assert_allclose(y_mix[m, i].numpy(), a * ys[m, i].numpy() + (1 - a) * ys[m, j].numpy(), rtol=1e-6)


def test_mixed_labels_stay_distributions():
    _, y = hand_batch()
    lam, perm = draw_mixing(parse_mixup("beta=0.5,lambda=per-pair"), np.random.default_rng(0), 50, 3, 3)
    y_mix = mix_pairs(torch.zeros(50, 3, 3, 2, 1, 1), torch.from_numpy(np.broadcast_to(y, (50, 3, 3, 2)).copy()),
                      torch.from_numpy(lam), torch.from_numpy(perm))[1]
    assert torch.all(y_mix >= 0) and torch.all(y_mix <= 1)
    torch.testing.assert_close(y_mix.sum(-1), torch.ones(50, 3, 3))


def test_draw_mixing_one_lambda_and_one_shuffle_per_step_and_member():
    spec = parse_mixup("beta=8")
    lam, perm = draw_mixing(spec, np.random.default_rng(1), steps=4, members=3, batch=5)
    assert lam.shape == (4, 3, 1) and perm.shape == (4, 3, 5)
    assert np.all(np.sort(perm, axis=-1) == np.arange(5))
    assert len(np.unique(lam)) == 12  # every (step, member) has its own draw
    lam2, perm2 = draw_mixing(spec, np.random.default_rng(1), steps=4, members=3, batch=5)
    np.testing.assert_array_equal(lam, lam2)
    np.testing.assert_array_equal(perm, perm2)
    per_pair, _ = draw_mixing(parse_mixup("beta=8,lambda=per-pair"), np.random.default_rng(1), 4, 3, 5)
    assert per_pair.shape == (4, 3, 5)


def test_beta_8_concentrates_lambda_near_half():
    lam8, _ = draw_mixing(parse_mixup("beta=8"), np.random.default_rng(2), 4000, 1, 2)
    lam05, _ = draw_mixing(parse_mixup("beta=0.5"), np.random.default_rng(2), 4000, 1, 2)
    assert abs(lam8.mean() - 0.5) < 0.02 and lam8.std() < 0.15  # Beta(8, 8): std 0.121
    assert lam05.std() > 0.3  # Beta(0.5, 0.5): std 0.354, mass near 0 and 1


def test_parse_mixup_grammar():
    assert parse_mixup("none") == MixupSpec()
    s = parse_mixup("beta=8")
    assert s.enabled and s.beta == 8.0 and s.mode == "both" and s.lam == "per-batch"
    s = parse_mixup("beta=8,mode=mixed-only,lambda=per-pair")
    assert (s.mode, s.lam) == ("mixed-only", "per-pair")
    assert parse_mixup(s.to_spec()) == s
    assert parse_mixup("mcp").resolve("metaworld").beta == 0.5
    assert parse_mixup("beta=auto").resolve("dmc").beta == 8.0
    assert parse_mixup("beta=2").resolve("metaworld").beta == 2.0


@pytest.mark.parametrize("spec", ["beta=8,foo=1", "beta=-1", "beta=x", "mode=both", "beta=8,mode=weird",
                                  "beta=8,lambda=per-step", "", "beta", "beta=8,beta=2", "beta=nan"])
def test_parse_mixup_rejects(spec):
    with pytest.raises(PrefDataError):
        parse_mixup(spec)


def test_auto_beta_needs_known_domain():
    with pytest.raises(PrefDataError, match="domain"):
        parse_mixup("mcp").resolve("atari")
