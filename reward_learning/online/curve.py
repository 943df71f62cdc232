"""Learning curves of online runs: one CSV row per evaluation, and a PNG of true return (DMControl)
or success rate (Meta-world) against environment steps."""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from prefdata.common.atomic import atomic_path
from prefdata.common.errors import PrefDataError


@dataclass
class CurvePoint:
    """One evaluation of the agent."""

    step: int
    """Environment steps taken so far."""
    episodes: int
    """Training episodes started so far."""
    queries: int
    """Teacher queries asked so far (the feedback budget spent)."""
    labels: int
    """Answered queries (queries minus skipped)."""
    eval_return: float
    """Mean true return of the evaluation episodes (deterministic policy)."""
    eval_return_std: float
    """Their standard deviation."""
    eval_success: float
    """Fraction of evaluation episodes that succeeded at any step (Meta-world); NaN elsewhere."""
    eval_learned_return: float
    """Mean return of the same episodes under the learned reward the agent trains on (NaN for the
    true-reward baseline)."""
    train_return: float
    """Mean true return of the last 10 finished training episodes (NaN before the first)."""
    wall_s: float
    """Seconds of wall time the run has taken so far (summed over resumed parts)."""
    reward_spearman: float = math.nan
    """Spearman correlation between the learned and the true return over the agent's last 10 finished
    training episodes (NaN before 3 of them, or without a learned reward): reward hacking shows as
    this falling while the learned return rises."""
    ensemble_std: float = math.nan
    """Mean over the evaluation episodes' steps of the ensemble members' std of the per-step reward:
    how far the agent has gone from what the reward knows."""


COLUMNS = [f.name for f in fields(CurvePoint)]


def write_curve(path: str | os.PathLike, points: Sequence[CurvePoint]) -> Path:
    """The whole curve, atomically (replacing the previous file: the curve only grows)."""
    with atomic_path(path, force=True) as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=COLUMNS)
            w.writeheader()
            for p in points:
                w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in asdict(p).items()})
    return Path(path)


def read_curve(path: str | os.PathLike) -> list[CurvePoint]:
    path = Path(path)
    if not path.is_file():
        raise PrefDataError(f"{path}: no learning curve there")
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        names = list(reader.fieldnames or [])
        # Curves written before the two hacking columns existed have all the others.
        if names != COLUMNS and names != COLUMNS[:-2]:
            raise PrefDataError(f"{path}: not a learning curve of pebble-finetune (columns {reader.fieldnames})")
        out = []
        for row in reader:
            values: dict[str, Any] = {f.name: (int(row[f.name]) if f.type in (int, "int") else float(row[f.name]))
                                      for f in fields(CurvePoint) if f.name in row}
            out.append(CurvePoint(**values))
    return out


def _reference(value: dict, success: bool) -> float:
    """A reference line's value from an evaluation's statistics (``prefdata.rl.evaluation`` keys, or
    the ``return`` / ``success`` keys of run folders written before them)."""
    if success:
        return float(value.get("success_rate", value.get("success", math.nan)))
    return float(value.get("return_mean", value.get("return", math.nan)))


def plot_curves(runs: Sequence[tuple[str, Sequence[CurvePoint]]], out: str | os.PathLike, title: str = "",
                references: Sequence[tuple[str, dict]] = (), force: bool = True, learned_axis: bool = False) -> Path:
    """One line per (name, curve), and a dashed line per (name, {"return": R, "success": S})
    reference (the random policy). The y-axis is the success rate when every curve has one
    (Meta-world), else the true return; a shaded band shows +- one std of the evaluation episodes.
    ``learned_axis``: the learned return of the same evaluation episodes on a second y-axis (dotted),
    so a learned return that rises while the true one does not is seen at once."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    success = all(p and all(not math.isnan(q.eval_success) for q in p) for _, p in runs)
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, points in runs:
        x = [p.step for p in points]
        if success:
            ax.plot(x, [p.eval_success for p in points], marker="o", ms=3, label=name)
        else:
            y = [p.eval_return for p in points]
            s = [p.eval_return_std for p in points]
            ax.plot(x, y, marker="o", ms=3, label=name)
            ax.fill_between(x, [a - b for a, b in zip(y, s)], [a + b for a, b in zip(y, s)], alpha=0.2)
    for k, (name, value) in enumerate(references):
        ax.axhline(_reference(value, success), linestyle="--", color=f"C{len(runs) + k}", label=name)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("success rate" if success else "true return (evaluation)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    if learned_axis and any(not math.isnan(p.eval_learned_return) for _, pts in runs for p in pts):
        right = ax.twinx()
        for k, (name, points) in enumerate(runs):
            right.plot([p.step for p in points], [p.eval_learned_return for p in points], linestyle=":", marker="x",
                       ms=3, color=f"C{k}", label=f"{name}: learned return")
        right.set_ylabel("learned return (same episodes)")
        h2, l2 = right.get_legend_handles_labels()
        handles, labels = handles + h2, labels + l2
    ax.legend(handles, labels, fontsize=8)
    fig.tight_layout()
    with atomic_path(out, force=force) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
    return Path(out)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m reward_learning.online.curve RUN_DIR... --out FIG.png``: overlay the curves of finished runs."""
    import argparse
    import json

    from prefdata.common.cli import run_cli

    p = argparse.ArgumentParser(prog="python -m reward_learning.online.curve",
                                description="Overlay the learning curves of pebble-finetune run folders, with "
                                            "the random policy of the first as a dashed line.")
    p.add_argument("runs", nargs="+", metavar="RUN_DIR[=NAME]", help="run folders, optionally named")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--title", default="")
    p.add_argument("--force", action="store_true", help="overwrite --out")

    def cmd(args) -> int:
        curves: list[tuple[str, list[CurvePoint]]] = []
        references: list[tuple[str, dict]] = []
        for item in args.runs:
            folder, _, name = item.partition("=")
            curves.append((name or Path(folder).name, read_curve(Path(folder) / "curve.csv")))
            summary = Path(folder) / "summary.json"
            if not references and summary.is_file():
                references.append(("random policy", json.loads(summary.read_text())["random_policy"]))
        plot_curves(curves, args.out, args.title, references, force=args.force)
        print(args.out)
        return 0

    p.set_defaults(func=cmd)
    return run_cli(p, argv)


if __name__ == "__main__":
    import sys

    sys.exit(main())
