"""The robustness benchmark's cell: train one reward learner on one corrupted dataset, then judge it
at three checkpoints (early, middle, final) and report how much of the corruption it memorised.

A grid names learners on its ``learner`` axis as ``METHOD_SPEC[+MIXUP_SPEC]``: ``pebble`` (plain
Bradley-Terry), ``mcp`` (PEBBLE + MCP mixup with the domain's beta, ``pebble+mcp``), ``gce,q=0.7``,
``surf+mcp`` (MCP + SURF), ``pebble+beta=auto,lambda=per-pair`` and so on: any ``--method`` and
``--mixup`` of ``reward-train``, so every learner of a grid shares the trainer, the data, the
validation split, the initial weights and the batch order of its seed (paired comparisons).

Four learners are the policy check's reference lines, on the cell's own data (so they pair with the
learners by seed, and a grid whose seeds vary the data varies theirs): ``true`` and ``zero`` (IQL on
the true reward, and on a zero reward: behaviour cloning of the pool; no reward is trained, and the
cell reports only the policy metrics; they need a ``[policy]`` table), ``oracle`` (PEBBLE on the
same queries labelled by the oracle, ``prefdata relabel``: what clean labels would give) and
``oracle-N`` (PEBBLE on N fresh uniform queries of the same pool labelled by the oracle, e.g.
``oracle-1000``: what a large clean dataset would give; the pool and held-out episodes are
regenerated from the dataset's own recipe and checked equal to the cell's).

Returned metrics (flat numbers, for the sweep's results log):
- the evaluation of the final weights (``eval.evaluate``: Spearman, accuracy and ECE against the
  oracle and against the teacher's labels, NLL, EPIC where available) under their own names;
- ``early_*`` and ``middle_*``: the same metrics for the snapshots after 1/4 and 1/2 of the epochs,
  and ``best_*``: the best of the three checkpoints for each metric (an oracle's early stopping:
  an upper bound a user without clean labels cannot pick);
- ``spearman_q1`` .. ``spearman_q4``: Spearman within each quartile of the held-out true returns;
- the final epoch's memorisation metrics of ``metrics.jsonl`` (``memorized_frac``,
  ``train_acc_clean``, ``val_conf``, and ``kept_frac``, ``flipped_frac``, ``filter_precision``,
  ``filter_recall`` for learners that select or flip pairs), and ``memorized_frac_at_01`` ..
  ``memorized_frac_at_10``: memorised share after each tenth of training, for the curves.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy import stats

from bench.cells import default as default_cell
from eval.evaluation import EvalConfig, evaluate_model
from eval.registry import lower_is_better, with_plugins
from prefdata.common.errors import PrefDataError
from prefdata.format import PreferenceDataset

CHECKPOINTS = (("early", 0.25), ("middle", 0.5))
"""Snapshots judged besides the final weights, as fractions of the run's epochs."""
JUDGED = ("spearman_episode", "spearman_step", "accuracy_oracle", "ece", "nll", "accuracy_labels",
          "ece_labels", "nll_labels", "epic")
"""Evaluation keys reported per checkpoint (their directions: ``eval.registry``)."""
MEMORISATION = ("memorized_frac", "train_acc_clean", "val_conf", "val_oracle_acc", "kept_frac",
                "flipped_frac", "filter_precision", "filter_recall")
CURVE_POINTS = 10


REFERENCES = ("true", "zero", "oracle")
"""The reference learners (the module docstring), besides ``oracle-N``."""


def oracle_pairs(learner: str) -> int | None:
    """N of an ``oracle-N`` learner, else None."""
    name, sep, n = learner.partition("-")
    if name != "oracle" or not sep:
        return None
    if not n.isdigit() or int(n) < 1:
        raise PrefDataError(f"grid: learner {learner!r}: oracle-N takes a positive number of pairs, e.g. oracle-1000")
    return int(n)


def split_learner(learner: str) -> tuple[str, str]:
    """``"surf+mcp"`` -> ("surf", "mcp"); ``"mcp"`` -> ("pebble", "mcp"); ``"gce,q=0.7"`` -> ("gce,q=0.7", "none")."""
    if not isinstance(learner, str) or not learner.strip():
        raise PrefDataError(f"grid: a learner is a 'METHOD[+MIXUP]' string, got {learner!r}")
    method, _, mixup = learner.strip().partition("+")
    if method == "mcp" and not mixup:
        return "pebble", "mcp"
    return method, mixup or "none"


def resolve(params: dict) -> dict:
    """The default cell's config with the ``learner`` axis turned into TrainConfig's method and mixup."""
    params = dict(params)
    learner = params.pop("learner", None)
    if learner is None:
        raise PrefDataError("grid: the robustness cell needs a 'learner' axis (e.g. learner = [\"pebble\", \"mcp\"])")
    if "method" in params or "mixup" in params:
        raise PrefDataError("grid: give learners on the 'learner' axis, not 'method' or 'mixup'")
    if learner in ("true", "zero") and "policy" not in params:
        raise PrefDataError(f"grid: the reference learner {learner!r} is a policy check; it needs a [policy] table")
    reference = learner in REFERENCES or (isinstance(learner, str) and oracle_pairs(learner) is not None)
    method, mixup = ("pebble", "none") if reference else split_learner(learner)
    config = default_cell.resolve({**params, "method": method, "mixup": mixup})
    config["learner"] = learner
    return config


def _snapshot_every(dataset: Path, train: dict) -> tuple[int, int]:
    """(save_every, epochs) such that the snapshots fall on the checkpoint fractions of the run."""
    from reward_learning.batches import read_pairs, split_validation
    from reward_learning.trainer import TrainConfig, make_plan

    config = TrainConfig(**train)
    with PreferenceDataset(dataset) as ds:
        pairs = read_pairs(ds, config.annotators)
    # The split's size does not depend on its generator, only on the fraction and the pair count.
    n_train = len(split_validation(pairs, config.val_fraction, config.val_max_pairs, np.random.default_rng(0))[0])
    epochs = make_plan(config, n_train).epochs
    return max(1, int(round(epochs * CHECKPOINTS[0][1]))), epochs


def _quartile_spearman(result: dict) -> dict[str, float]:
    true = np.asarray(result["episodes"]["true_return"], dtype=float)
    pred = np.asarray(result["episodes"]["pred_return"], dtype=float)
    edges = np.quantile(true, [0.25, 0.5, 0.75])
    which = np.searchsorted(edges, true, side="right")
    out = {}
    for q in range(4):
        sel = which == q
        rho = stats.spearmanr(true[sel], pred[sel]).statistic if sel.sum() >= 3 else math.nan
        out[f"spearman_q{q + 1}"] = float(rho)
    return out


def _metric(result: dict, key: str) -> float:
    value = result.get(key)
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan


def _memorisation(run_dir: Path) -> dict[str, float]:
    lines = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines() if x.strip()]
    final = lines[-1]
    out = {k: _metric(final, k) for k in MEMORISATION}
    for i in range(1, CURVE_POINTS + 1):
        # the last measured epoch at or before this tenth (train.metrics_every > 1 leaves gaps)
        upto = lines[:min(len(lines), math.ceil(i * len(lines) / CURVE_POINTS))]
        measured = [x for x in upto if x.get("memorized_frac") is not None]
        out[f"memorized_frac_at_{i:02d}"] = _metric(measured[-1] if measured else {}, "memorized_frac")
    return out


def _oracle_labels(dataset: Path, out: Path) -> Path:
    """The cell's queries labelled by the oracle (same pool, pairs and held-out episodes), written
    once per cell; a file a killed attempt left half-written is never there (atomic writes)."""
    if out.exists():
        return out
    from prefdata.relabel import relabel
    from prefdata.teachers import Annotator, parse_teacher

    oracle = parse_teacher("oracle")
    return relabel(dataset, out, [Annotator(oracle.name, oracle)], command="reward-sweep (oracle reference)")


def _oracle_pairs_dataset(dataset: Path, out: Path, n: int) -> Path:
    """The ``oracle-N`` reference's data: the cell's pool and held-out episodes, regenerated from the
    dataset's recipe (its env and pool mix, master seed, episode counts, segment length: the pool's
    rollouts depend on nothing else), with ``n`` uniform queries labelled by the oracle. Written once
    per cell, atomically; the regenerated pool is checked equal to the cell's, array by array."""
    from bench.data import _build
    from prefdata.format import load
    from prefdata.generate import GenerateConfig, generate
    from prefdata.sources import resolve as resolve_source
    from prefdata.teachers import Annotator, parse_teacher

    with load(dataset) as ds:
        attrs = dict(ds.attrs)
    stored: dict = attrs["source"] if isinstance(attrs.get("source"), dict) else {}
    options = {k: stored[k] for k in ("mix", "expert_share") if k in stored}  # what describe() records of the pool mix
    source = resolve_source(str(attrs["env"]), **options)
    if json.dumps(source.describe(), sort_keys=True) != json.dumps(stored, sort_keys=True):
        raise PrefDataError(f"{dataset}: its pool's source is not what `--env {attrs['env']}` gives now, so the oracle-{n} "
                            "reference cannot regenerate its pool")
    oracle = parse_teacher("oracle")
    config = GenerateConfig(n_pairs=n, annotators=[Annotator(oracle.name, oracle)],
                            segment_length=int(attrs["segment_length"]), n_pool_episodes=int(attrs["n_pool_episodes"]),
                            n_heldout=int(attrs["n_heldout_episodes"]), seed=int(attrs["seed"]),
                            command=f"reward-sweep (oracle-{n} reference of {Path(dataset).name})")

    def write(tmp: Path) -> None:
        generate(source, config, tmp)
        with load(tmp) as made, load(dataset) as cell:
            for split in ("pool", "heldout"):
                a, b = getattr(made, split), getattr(cell, split)
                if not all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("obs", "act", "reward", "offsets")):
                    raise PrefDataError(f"{dataset}: the regenerated {split} episodes differ from the cell's; the "
                                        f"oracle-{n} reference needs the same episodes")

    return _build(out, write)


def run(dataset: Path, config: dict, workdir: Path) -> dict:
    """Train (resuming a killed attempt), judge the three checkpoints, return the flat metrics."""
    import reward_learning
    from reward_learning.trainer import TrainConfig, train

    if config["learner"] in ("true", "zero"):  # a reference line: IQL on the dataset's own reward
        from eval.policy import policy_metrics

        return policy_metrics(dataset, None, workdir / "policy", config["policy"], config["train"]["seed"],
                              reward=config["learner"])
    if config["learner"] == "oracle":
        dataset = _oracle_labels(dataset, workdir / "oracle.h5")
    n_oracle = oracle_pairs(config["learner"])
    if n_oracle is not None:
        dataset = _oracle_pairs_dataset(dataset, workdir / f"oracle-{n_oracle}.h5", n_oracle)
    every, epochs = _snapshot_every(dataset, config["train"])
    train_config = TrainConfig(**{**config["train"], "save_every": every})
    run_dir = train(dataset, train_config, workdir / "run", resume=True)
    evaluation = EvalConfig(**config["eval"])
    judged: dict[str, dict] = {}
    with PreferenceDataset(dataset) as ds:
        for name, fraction in CHECKPOINTS:
            epoch = every * max(1, int(round(fraction / CHECKPOINTS[0][1])))
            judged[name] = evaluate_model(reward_learning.load(run_dir, epoch=min(epoch, epochs)), ds, evaluation)
        final = evaluate_model(reward_learning.load(run_dir), ds, evaluation)
    from prefdata.common.atomic import replace_text

    replace_text(workdir / "eval.json", json.dumps(final, indent=1, allow_nan=True) + "\n", "evaluation")
    keys = with_plugins(JUDGED)  # every installed plug-in metric is judged beside the built-ins
    metrics = {k: _metric(final, k) for k in keys}
    for name, result in judged.items():
        metrics.update({f"{name}_{k}": _metric(result, k) for k in keys})
    for k in keys:
        values = [metrics[k]] + [metrics[f"{name}_{k}"] for name, _ in CHECKPOINTS]
        finite = [v for v in values if math.isfinite(v)]
        pick = min if lower_is_better(k) else max
        metrics[f"best_{k}"] = pick(finite) if finite else math.nan
    metrics.update(_quartile_spearman(final))
    metrics.update(_memorisation(run_dir))
    metrics["epochs"] = float(epochs)
    if config.get("policy") is not None:
        from eval.policy import policy_metrics

        metrics.update(policy_metrics(dataset, run_dir, workdir / "policy", config["policy"], config["train"]["seed"]))
    return metrics
