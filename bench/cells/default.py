"""The default cell of a sweep: train a reward ensemble on the cell's dataset, then evaluate it.

``[train]`` and the ``[grid]`` axes other than teacher and data_seed are fields of
``reward_learning.TrainConfig`` (mixup, seed, epochs, hidden, ...); ``[eval]`` holds fields of
``eval.EvalConfig`` (n_pairs, pair_seed, ece_bins). The run folder is ``work/run`` in the cell's
folder and the full evaluation ``work/eval.json``; the numeric metrics go to the sweep's table.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from prefdata.common.errors import PrefDataError
from prefdata.common.runfolder import write_json

_FIXED = {"command": "reward-sweep", "threads": 1}
"""Set by the sweep, not by the grid: every cell computes on one thread (parallelism is the
engine's), which also keeps a cell's result independent of the machine's core count."""


def _build(cls, params: dict, where: str):
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(params) - names)
    if unknown:
        raise PrefDataError(f"grid: unknown setting(s) {', '.join(unknown)} in {where}; "
                            f"known: {', '.join(sorted(names - set(_FIXED)))}")
    try:
        return cls(**params)
    except (TypeError, ValueError) as e:
        raise PrefDataError(f"grid: bad value in {where}: {e}") from None


def resolve(params: dict) -> dict:
    """``{"train": TrainConfig fields, "eval": EvalConfig fields}``, every default filled in."""
    from eval.evaluation import EvalConfig
    from reward_learning.trainer import TrainConfig

    params = dict(params)
    eval_params = params.pop("eval", {})
    policy_params = params.pop("policy", None)
    fixed = sorted(set(params) & set(_FIXED))
    if fixed:
        raise PrefDataError(f"grid: {', '.join(fixed)} cannot be set in a sweep (every cell runs on one thread; "
                            "use --workers for parallelism)")
    if not isinstance(params.get("mixup", "none"), str):
        raise PrefDataError(f"grid: mixup values are spec strings such as 'none' or 'beta=8', got {params['mixup']!r}")
    train = _build(TrainConfig, {**params, **_FIXED}, "[train]/[grid]")
    evaluation = _build(EvalConfig, eval_params, "[eval]")
    out = {"train": dataclasses.asdict(train), "eval": dataclasses.asdict(evaluation)}
    if policy_params is not None:  # only then: cells of grids without [policy] keep their keys
        from eval.policy import policy_settings

        out["policy"] = policy_settings(policy_params)
    return out


_IDENTITY = ("seed",)
"""Numeric keys of an evaluation result that name the run rather than measure it."""


def _numeric(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def run(dataset: Path, config: dict, workdir: Path) -> dict:
    """Train (resuming a run a killed attempt left behind), evaluate, return the numeric metrics."""
    from eval.config import METRICS
    from eval.evaluation import EvalConfig, evaluate
    from reward_learning.trainer import TrainConfig, train

    run_dir = train(dataset, TrainConfig(**config["train"]), workdir / "run", resume=True)
    result = evaluate(run_dir, dataset, EvalConfig(**config["eval"]))
    write_json(workdir / "eval.json", result, indent=1, allow_nan=True)
    metrics = {k: v for k, v in result.items() if _numeric(v) and k not in _IDENTITY}
    metrics.update({k: math.nan for k in METRICS if result.get(k, 0) is None})
    return metrics
