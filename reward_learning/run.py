"""The run folder: what a training run writes, how it resumes, and how a finished run is loaded.

Layout of ``runs/NAME/``::

    config.json              resolved config, mixup, schedule, dataset identity (path, sha256), versions, command
    metrics.jsonl            one JSON line per epoch: train loss/acc, val loss/acc, val accuracy vs oracle labels
    checkpoint.safetensors   weights, Adam state, batch order and generator states (prefdata.common.checkpoint)
    snapshots/epoch-NNNN.safetensors   weights after epoch NNNN (``--save-every K``)
    weights.safetensors      final weights (written when the run finishes)
    summary.json             written last: the run is complete once it exists
    INCOMPLETE               present while the run is unfinished (killed runs keep it)
    .prefdata-run            the marker: only such a folder is resumed or replaced (--force)

The folder's mechanics (marker, INCOMPLETE, summary, atomic fsynced writes) are
``prefdata.common.runfolder``'s; this module holds what is particular to reward training. It reads and
writes files only: what a checkpoint holds is the trainer's (``Trainer.checkpoint``), what a loaded
run predicts is ``reward_learning.model.RewardModel``'s.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save

from prefdata.common.atomic import atomic_path, write_bytes
from prefdata.common.checkpoint import load_state, save_state
from prefdata.common.errors import PrefDataError
from prefdata.common.readers import read_json_inside
from prefdata.common.runfolder import RunFolder, settings_that_differ, write_json
from prefdata.common.version import __version__
from reward_learning.config import Plan, State, TrainConfig
from reward_learning.folder import CHECKPOINT, CONFIG, KIND, METRICS, SNAPSHOTS, WEIGHTS, check_finished, snapshot_path
from reward_learning.mixup import MixupSpec
from reward_learning.model import RewardEnsemble, RewardModel

META_KEY = "reward_learning"


def run_folder(out: Path) -> RunFolder:
    return RunFolder(out, KIND, (CONFIG, METRICS, CHECKPOINT, WEIGHTS))


def run_info(config: TrainConfig, mixup: MixupSpec, dataset: dict, plan: Plan, n_train: int,
             n_val: int) -> dict:
    """The content of config.json."""
    return {
        "config": asdict(config),
        "mixup": {"spec": mixup.to_spec(), **asdict(mixup)},
        "schedule": {"kind": config.schedule, "epochs": config.epochs, "steps_per_epoch": plan.steps_per_epoch,
                     "total_steps": plan.total_steps, "planned_epochs": plan.epochs,
                     "early_stop_acc": config.early_stop_acc if config.schedule == "pebble" else None,
                     "rule": ("epochs of per-member permutations, early stop on training accuracy"
                              if config.schedule == "pebble" else "ceil(epochs * n_train / batch) iterations")},
        "split": {"n_train": n_train, "n_val": n_val, "val_fraction": config.val_fraction},
        "model": {"in_dim": dataset["obs_dim"] + dataset["act_dim"], "hidden": config.hidden,
                  "layers": config.layers, "members": config.members, "activation": "leaky_relu(0.01)",
                  "output": "tanh", "loss": "soft cross-entropy of Bradley-Terry segment sums"},
        "dataset": dataset,
        "package_version": __version__,
        "torch_version": torch.__version__,
        "command": config.command,
    }


def _check_same_run(out: Path, old: dict, new: dict) -> None:
    d_old, d_new = old.get("dataset", {}), new["dataset"]
    if (d_old.get("obs_dim"), d_old.get("act_dim")) != (d_new["obs_dim"], d_new["act_dim"]):
        raise PrefDataError(
            f"{out} was trained with obs_dim={d_old.get('obs_dim')}, act_dim={d_old.get('act_dim')}; "
            f"the dataset {d_new['path']} has obs_dim={d_new['obs_dim']}, act_dim={d_new['act_dim']}")
    if d_old.get("sha256") != d_new["sha256"]:
        raise PrefDataError(f"{out} was trained on another dataset ({d_old.get('path')}, sha256 "
                            f"{str(d_old.get('sha256'))[:12]}...); refusing to resume it on {d_new['path']}")
    old_config = dict(old.get("config", {}))
    if old_config.get("surf") == "auto":  # runs before SURF's settings moved into --method left it at its default
        del old_config["surf"]
    diff = settings_that_differ(old_config, new["config"], may_change=("command",))
    if diff:
        raise PrefDataError(f"{out} was started with other settings ({', '.join(diff)} differ); "
                            "resume with the same options or use another --out")


def prepare_folder(out: Path, info: dict, resume: bool, force: bool) -> str:
    """Create or reopen the run folder. Returns 'fresh', 'resume' (a checkpoint or the folder of a
    run killed before its first epoch ended) or 'done' (a finished run, left untouched)."""
    folder = run_folder(out)
    if folder.open(resume, force, "training has not finished; `reward-train ... --resume` continues it") == "fresh":
        write_json(out / CONFIG, info)
        folder.write_text(METRICS, "")
        return "fresh"
    _check_same_run(out, read_json_inside(out / CONFIG, {"config": dict, "dataset": dict}), info)
    if folder.finished():
        return "done"
    if not (out / CHECKPOINT).exists():
        folder.write_text(METRICS, "")
    return "resume"


def append_metrics(out: Path, metrics: dict) -> None:
    """One epoch's line, appended without following a link (``RunFolder.append``) and synced."""
    run_folder(out).append(METRICS, json.dumps(metrics) + "\n", sync=True)


def has_checkpoint(out: Path) -> bool:
    return (out / CHECKPOINT).exists()


def _cpu(t: torch.Tensor) -> torch.Tensor:
    return t.detach().to("cpu").contiguous()


def _one_key(meta: dict) -> dict[str, str]:
    """safetensors metadata as one sorted JSON string: the library writes several keys in a random
    order, which would make files of identical runs differ in their bytes."""
    return {META_KEY: json.dumps(meta, sort_keys=True)}


def checkpoint_path(out: Path) -> Path:
    return out / CHECKPOINT


def save_checkpoint(out: Path, checkpoint: dict[str, Any]) -> None:
    """The trainer's ``checkpoint`` (weights, Adam state, batch order, state, generator states), in one
    atomically replaced file."""
    save_state(out / CHECKPOINT, checkpoint)


def load_checkpoint(out: Path) -> dict[str, Any]:
    """What ``save_checkpoint`` wrote; a damaged file is a one-line error."""
    try:
        return load_state(out / CHECKPOINT)
    except PrefDataError as e:
        raise PrefDataError(f"{e}; start again without --resume") from None


def keep_metrics(out: Path, epochs: int) -> None:
    """Cut metrics.jsonl back to its first ``epochs`` lines (those of a restored checkpoint)."""
    folder = run_folder(out)
    lines = folder.read_text(METRICS).splitlines()[:epochs]
    folder.write_text(METRICS, "".join(line + "\n" for line in lines))


def _save_weights(path: Path, model: RewardEnsemble) -> None:
    meta = {"format": "reward_learning.RewardEnsemble", "in_dim": model.in_dim, "hidden": model.hidden,
            "layers": model.layers, "members": model.members}
    with atomic_path(path, force=True) as tmp:
        write_bytes(tmp, save({k: _cpu(v) for k, v in model.state_dict().items()}, metadata=_one_key(meta)), "weights")


def save_snapshot(out: Path, model: RewardEnsemble, epoch: int) -> None:
    """The weights after ``epoch`` (``--save-every``), in the final weights' format."""
    (out / SNAPSHOTS).mkdir(exist_ok=True)
    _save_weights(snapshot_path(out, epoch), model)


def finish(out: Path, model: RewardEnsemble, state: State, seconds: float) -> None:
    """Final weights, then summary.json (the completion mark), then drop the INCOMPLETE marker."""
    _save_weights(out / WEIGHTS, model)
    run_folder(out).finish({"done": True, "epochs": state.epoch, "steps": state.step, "stopped": state.stopped,
                            "final": state.last_metrics, "train_seconds": round(seconds, 3)})


def load(run_dir: str | os.PathLike, epoch: int | None = None) -> RewardModel:
    """Open a finished run folder for inference (CPU): its final weights, or with ``epoch`` the
    snapshot kept after that epoch (``reward-train --save-every``)."""
    run_dir = Path(run_dir)
    info, summary, path = check_finished(run_dir, epoch)  # validated, before any tensor is built
    m = info["model"]
    model = RewardEnsemble(int(m["in_dim"]), int(m["hidden"]), int(m["layers"]), int(m["members"]))
    try:
        weights = load_file(str(path))
        model.load_state_dict(weights)
    except Exception as e:  # a damaged or foreign weights file: safetensors / torch error types vary
        raise PrefDataError(f"{path}: cannot load the weights ({e})") from None
    model.eval()
    return RewardModel(model, int(info["dataset"]["obs_dim"]), int(info["dataset"]["act_dim"]), info=info,
                       summary=summary, run_dir=run_dir, epoch=epoch)
