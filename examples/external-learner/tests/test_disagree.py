"""The plug-in as a user runs it: installed beside prefdata, found by name by reward-train and
reward-eval, its setting checked, and its weights doing what its docstring says."""

import json
import subprocess

import numpy as np
import torch

from reward_learning.methods import METHODS, parse_method
from reward_learning.methods.base import TrainingView


def sh(*cmd, cwd):
    return subprocess.run(list(cmd), cwd=cwd, capture_output=True, text=True)


def test_reward_train_and_reward_eval_find_it_by_name(tmp_path):
    assert "disagree" in METHODS
    r = sh("prefdata", "generate", "--env", "synthetic", "--n", "200", "--teacher", "mistake,eps=0.3", "--out", "d.h5",
           cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = sh("reward-train", "d.h5", "--method", "disagree,k=5", "--out", "run", "--hidden", "16", "--layers", "1",
           "--epochs", "3", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert "disagree" in json.dumps(config)
    r = sh("reward-eval", "run", "--dataset", "d.h5", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert -1 <= json.loads(r.stdout)["spearman_episode"] <= 1


def test_a_bad_setting_is_one_line_and_exit_2(tmp_path):
    r = sh("prefdata", "generate", "--env", "synthetic", "--n", "50", "--out", "d.h5", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = sh("reward-train", "d.h5", "--method", "disagree,k=-1", "--out", "run", cwd=tmp_path)
    assert r.returncode == 2 and "k" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "run").exists()


def view(logits: torch.Tensor) -> TrainingView:
    n = logits.shape[1]
    return TrainingView(label=torch.zeros(n, 2), corrupted=None, train_logits=lambda: logits,
                        val_label=torch.zeros(0, 2), val_logits=lambda: torch.zeros(logits.shape[0], 0, 2),
                        rng=np.random.default_rng(0), device=torch.device("cpu"), gather=lambda s: s,
                        segment_length=1)


def test_disputed_pairs_weigh_less_and_a_batch_keeps_mean_one():
    method = parse_method("disagree,k=5")
    agree = torch.tensor([[2.0, 0.0], [0.0, 2.0], [1.0, 0.0]])
    dispute = torch.tensor([[2.0, 0.0], [0.0, 2.0], [0.0, 1.0]])
    logits = torch.stack([agree, dispute, agree])  # three members; pair 2 disputed by one of them
    method.bind(view(logits))
    method.start_epoch(0, {})
    idx = torch.arange(3)
    w = method.weights(idx, torch.zeros(0), torch.zeros(0), lambda r: r)
    assert w is not None and torch.isclose(w.mean(), torch.tensor(1.0))
    assert w[0] == w[1] and w[2] < w[0]

