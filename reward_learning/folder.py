"""A reward-train run folder's file names and the checks of opening a finished one, without PyTorch:
``reward-eval`` refuses a missing, unfinished or damaged run before it imports PyTorch, with the
messages ``reward_learning.load`` gives, since ``load`` runs these same checks first."""

from __future__ import annotations

import os
from pathlib import Path

from prefdata.common.errors import PrefDataError
from prefdata.common.readers import read_reward_run

CONFIG, METRICS, CHECKPOINT = "config.json", "metrics.jsonl", "checkpoint.safetensors"
WEIGHTS, SUMMARY = "weights.safetensors", "summary.json"
KIND = "reward-train"
SNAPSHOTS = "snapshots"


def snapshot_path(run_dir: Path, epoch: int) -> Path:
    return run_dir / SNAPSHOTS / f"epoch-{epoch:04d}.safetensors"


def check_finished(run_dir: str | os.PathLike, epoch: int | None = None) -> tuple[dict, dict, Path]:
    """``config.json`` and ``summary.json`` of a finished run, validated (``read_reward_run``), and the
    weights file to open: the final weights, or with ``epoch`` the snapshot kept after that epoch
    (``reward-train --save-every``). One line naming the problem otherwise."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise PrefDataError(f"{run_dir}: no such run folder")
    if not (run_dir / CONFIG).is_file():
        raise PrefDataError(f"{run_dir}: not a run folder of {KIND} (no {CONFIG})")
    if not (run_dir / SUMMARY).exists() or not (run_dir / WEIGHTS).exists():
        raise PrefDataError(f"{run_dir}: the run has not finished (no {SUMMARY}); resume it with --resume")
    info, summary = read_reward_run(run_dir, (CONFIG, METRICS, CHECKPOINT, WEIGHTS, SNAPSHOTS))
    path = run_dir / WEIGHTS
    if epoch is not None:
        path = snapshot_path(run_dir, epoch)
        if not path.exists():
            kept = sorted(int(p.stem.split("-")[1]) for p in (run_dir / SNAPSHOTS).glob("epoch-*.safetensors"))
            raise PrefDataError(f"{run_dir}: no snapshot of epoch {epoch} (kept: "
                                f"{', '.join(map(str, kept)) or 'none; train with --save-every K'})")
    return info, summary, path
