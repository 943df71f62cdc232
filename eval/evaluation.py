"""``eval.evaluate(run_dir, dataset_path)``: every metric of a learned reward, on data it never saw.

- Episode level: the model's return of each held-out episode (sum of predicted per-step rewards)
  against the true return: Spearman (the paper's Figure 4) and Pearson; per step, Spearman over all
  held-out steps.
- Pair level: fresh pairs cut from the held-out episodes (see ``eval.pairs``), labelled by the oracle
  and by the dataset's own teacher. Accuracy against both, and the same accuracy of the TRUE reward,
  so that the gap (true reward minus model) is 0 for a perfect model even when labels are noisy.
- Calibration of the model's P(second preferred) on those pairs against the oracle labels (``ece``,
  ``nll``, ``brier``; the ``*_labels`` variants use the teacher's labels). See ``eval.calibration``.
- ``epic``: EPIC distance between the learned and the true reward over held-out transitions (see
  ``eval.epic``). It queries the true reward at states and actions that never occurred together, so
  it needs the environment's reward as a function (``TRUE_REWARDS``); elsewhere it is null, with
  ``epic_note`` saying why.
"""

from __future__ import annotations

import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

import reward_learning
from eval.calibration import probabilistic_scores, reliability
from eval.config import EvalConfig
from eval.epic import epic_distance, state_action
from eval.metrics import pair_accuracy, return_correlations, step_spearman
from eval.pairs import EvalPairs, heldout_pairs, require_heldout
from eval.registry import MetricInputs, plugins
from prefdata.common.errors import PrefDataError
from prefdata.episodes import EpisodeSet
from prefdata.format import PreferenceDataset, file_hash
from prefdata.reward_model import RewardModelProtocol

_PREDICT_ROWS = 65536  # rows per predict() call: bounds memory on 1000-step x 100-episode sets


def _synthetic_reward(obs: np.ndarray, act: np.ndarray) -> np.ndarray:
    from prefdata.synthetic import true_reward

    return true_reward(obs, act)


TRUE_REWARDS = {"synthetic": _synthetic_reward}
"""The true reward as a function of (obs, act), by the dataset's env: what EPIC needs. The simulators'
rewards are read off their physics and are known only on the stored steps."""


def predict_steps(model: RewardModelProtocol, episodes: EpisodeSet) -> np.ndarray:
    """The model's reward on every step of ``episodes``: (S,) float64."""
    out = np.empty(episodes.n_steps, dtype=np.float64)
    for a in range(0, episodes.n_steps, _PREDICT_ROWS):
        b = min(a + _PREDICT_ROWS, episodes.n_steps)
        out[a:b] = np.asarray(model.predict(episodes.obs[a:b], episodes.act[a:b]), dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(out)):
        raise PrefDataError("the reward model predicts NaN or infinite rewards on the held-out episodes")
    return out


def pair_probs(model: RewardModelProtocol, episodes: EpisodeSet, pairs: EvalPairs) -> np.ndarray:
    """(P,) float64: the model's probability that the second segment of each of ``pairs`` is better."""
    s0, s1 = pairs.steps[:, 0], pairs.steps[:, 1]
    p = np.asarray(model.preference_prob(episodes.obs[s0], episodes.act[s0], episodes.obs[s1], episodes.act[s1]),
                   dtype=np.float64).reshape(-1)
    if p.shape != (len(pairs),):
        raise PrefDataError(f"preference_prob returned shape {p.shape} for {len(pairs)} pairs")
    return p


def pair_scores(p: np.ndarray, pairs: EvalPairs, n_bins: int) -> dict[str, Any]:
    """Accuracy and calibration of the model's probabilities ``p`` on ``pairs``."""
    true_second = pairs.oracle_label[:, 1]  # the true reward's own "probability": 0, 1 (0.5 on ties)
    acc_oracle, n_oracle = pair_accuracy(p, pairs.oracle_label)
    rel = reliability(p, pairs.oracle_label, n_bins)
    out: dict[str, Any] = {
        "n_pairs": len(pairs), "n_pairs_oracle": n_oracle, "n_ties": pairs.n_ties,
        "accuracy_oracle": acc_oracle,
        "accuracy_oracle_gap": pair_accuracy(true_second, pairs.oracle_label)[0] - acc_oracle,
        "ece": rel.ece, "ece_bins": rel.n_bins, "overconfidence": rel.overconfidence,
        **probabilistic_scores(p, pairs.oracle_label),
        "reliability": {"edges": rel.edges.tolist(), "confidence": rel.confidence.tolist(),
                        "accuracy": rel.accuracy.tolist(), "count": rel.count.tolist()},
    }
    if pairs.label is None:
        out.update({"n_pairs_labels": 0, "accuracy_labels": None, "accuracy_labels_true_reward": None,
                    "accuracy_labels_gap": None, "ece_labels": None, "nll_labels": None, "brier_labels": None})
        return out
    kept = pairs.label_kept
    acc_labels, n_labels = pair_accuracy(p[kept], pairs.label)
    acc_true, _ = pair_accuracy(true_second[kept], pairs.label)
    scores = probabilistic_scores(p[kept], pairs.label)
    out.update({
        "n_pairs_labels": n_labels, "accuracy_labels": acc_labels, "accuracy_labels_true_reward": acc_true,
        "accuracy_labels_gap": acc_true - acc_labels,
        "ece_labels": reliability(p[kept], pairs.label, n_bins).ece,
        "nll_labels": scores["nll"], "brier_labels": scores["brier"],
    })
    return out


def evaluate_model(model: RewardModelProtocol, ds: PreferenceDataset, config: EvalConfig = EvalConfig()) -> dict[str, Any]:
    """All metrics of ``model`` on the held-out part of ``ds`` (see the module docstring)."""
    if (model.obs_dim, model.act_dim) != (ds.obs_dim, ds.act_dim):
        raise PrefDataError(f"the reward model takes obs_dim={model.obs_dim}, act_dim={model.act_dim} but "
                            f"{ds.path} has obs_dim={ds.obs_dim}, act_dim={ds.act_dim}: a run and a dataset "
                            "of different environments")
    heldout = require_heldout(ds)
    pred_step = predict_steps(model, heldout)
    pred_return = np.add.reduceat(pred_step, heldout.offsets[:-1])
    true_return = heldout.returns()
    result: dict[str, Any] = {
        "dataset": str(ds.path), "env": ds.attrs.get("env"), "teacher": ds.attrs.get("teacher"),
        "n_episodes": heldout.n_episodes, "n_steps": heldout.n_steps,
        **return_correlations(true_return, pred_return),
        "spearman_step": step_spearman(heldout.reward, pred_step),
        "pairs": "fresh pairs from the held-out episodes",
    }
    pairs = heldout_pairs(ds, config.n_pairs, config.pair_seed)
    p = pair_probs(model, heldout, pairs)
    result.update(pair_scores(p, pairs, config.ece_bins))
    truth = TRUE_REWARDS.get(str(ds.attrs.get("env")))
    if truth is None:
        result.update(epic=None, epic_note=f"env {ds.attrs.get('env')!r} gives its true reward only on the stored "
                                           "steps; EPIC needs it at any state and action")
    else:
        rng = np.random.default_rng(config.pair_seed)
        result.update(epic=epic_distance(state_action(model.predict), state_action(truth), heldout, rng),
                      epic_note="product of held-out state and action marginals, gamma 0.99")
    extra = plugins()
    if extra:
        kept = pairs.label_kept if pairs.label is not None else None
        inputs = MetricInputs(true_return, pred_return, heldout.reward, pred_step, p, pairs.oracle_label,
                              None if kept is None else p[kept], pairs.label)
        for m in extra:
            assert m.compute is not None  # plugins() has only metrics with a function
            if m.source == "labels" and pairs.label is None:
                result[m.name] = None
                continue
            try:
                result[m.name] = float(m.compute(inputs))
            except Exception as e:  # whatever someone else's metric raises
                raise PrefDataError(f"metric {m.name!r} failed: {type(e).__name__}: {e}") from None
    result["episodes"] = {"true_return": true_return.tolist(), "pred_return": pred_return.tolist()}
    result["eval_config"] = asdict(config)
    return result


def load_run(run_dir: str | os.PathLike, epoch: int | None = None):
    """The reward model of a run folder (its final weights, or the snapshot after ``epoch``), with a
    clear error for a missing or broken run."""
    return reward_learning.load(Path(run_dir), epoch)  # reward_learning.folder.check_finished first


def run_identity(model) -> dict[str, Any]:
    """Method, seed and training data of a loaded run, from its config.json."""
    info = dict(getattr(model, "info", {}) or {})
    config = dict(getattr(model, "config", {}) or {})
    dataset = dict(getattr(model, "dataset", {}) or {})
    mixup = info.get("mixup") or {"spec": config.get("mixup", "none")}
    method = method_name(mixup)
    learner = str(config.get("method", "pebble"))
    if learner != "pebble":  # the reward-learning method first, MCP's setting after it when on
        method = learner if method == "none" else f"{learner}+{method}"
    return {"method": method, "mixup": mixup.get("spec"), "seed": config.get("seed"),
            "epoch": getattr(model, "epoch", None),
            "trained_on": dataset.get("path"), "trained_on_sha256": dataset.get("sha256"),
            "train_split": info.get("split"), "schedule": (info.get("schedule") or {}).get("kind"),
            "model": info.get("model")}


def method_name(mixup: dict[str, Any]) -> str:
    """A short label of a run's mixup setting: 'none' (PEBBLE) or e.g. 'beta=8' (MCP with the paper's
    per-batch lambda on original plus mixed pairs); other options are appended."""
    if not mixup.get("enabled", mixup.get("spec", "none") != "none"):
        return "none"
    if "beta" not in mixup:
        return str(mixup.get("spec"))
    parts = [f"beta={float(mixup['beta']):g}" if mixup["beta"] is not None else "beta=auto"]
    if mixup.get("mode", "both") != "both":
        parts.append(f"mode={mixup['mode']}")
    if mixup.get("lam", "per-batch") != "per-batch":
        parts.append(f"lambda={mixup['lam']}")
    return ",".join(parts)


def evaluate(run_dir: str | os.PathLike, dataset_path: str | os.PathLike | None = None,
             config: EvalConfig = EvalConfig(), epoch: int | None = None) -> dict[str, Any]:
    """Evaluate the run in ``run_dir`` on the held-out part of the dataset at ``dataset_path``
    (default: the dataset the run was trained on, by the path in its config.json); with ``epoch``,
    the weights kept after that epoch (``reward-train --save-every``)."""
    model = load_run(run_dir, epoch)
    if dataset_path is None:
        dataset_path = (getattr(model, "dataset", None) or {}).get("path")
        if not dataset_path or not Path(dataset_path).is_file():
            raise PrefDataError(f"{run_dir}: its training dataset {dataset_path!r} is not there to evaluate on; "
                                "pass the dataset explicitly")
    with PreferenceDataset(dataset_path) as ds:
        result = evaluate_model(model, ds, config)
        sha = file_hash(ds.path)
    identity = run_identity(model)
    result = {"run": str(run_dir), **identity, "dataset_sha256": sha,
              "same_dataset": identity["trained_on_sha256"] == sha, **result}
    return result
