"""``reward-eval``: evaluate a learned reward on held-out data, or compare runs over seeds.

    reward-eval RUN --dataset DATASET [--json] [--plots DIR]
    reward-eval compare RUN... [--results FILE.jsonl] [--json] [--plots DIR]
    reward-eval policy [RUN] --dataset DATASET --out DIR [--reward learned|true|zero] [--steps N]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

from eval.config import EvalConfig
from eval.registry import HEADLINE, SUMMARY, with_plugins
from prefdata.common.cli import example, positive_int, print_json, run_cli
from prefdata.common.errors import PrefDataError
from prefdata.common.options import add_config_options, config_values
from prefdata.common.outputs import check_output_file, check_output_folder
from reward_learning.folder import check_finished

_SUMMARY_KEYS = SUMMARY


def _fmt(value: Any) -> str:
    return "-" if value is None else f"{value:.4f}" if isinstance(value, float) else str(value)


def format_result(r: dict[str, Any]) -> str:
    lines = [f"run      {r['run']}  (method {r['method']}, seed {r['seed']})",
             f"dataset  {r['dataset']}  (env {r['env']}, teacher {r['teacher']})"
             + ("" if r["same_dataset"] else "  [not the run's training dataset]"),
             f"episodes {r['n_episodes']} held-out ({r['n_steps']} steps); pairs {r['n_pairs']} fresh from them "
             f"({r['n_pairs_oracle']} with an oracle preference, {r['n_pairs_labels']} with a teacher preference)",
             f"ECE over {r['ece_bins']} confidence bins in [0.5, 1]; calibration against oracle labels "
             "(*_labels: against the teacher's labels)"]
    lines += [f"  {k:<28} {_fmt(r.get(k))}" for k in with_plugins(_SUMMARY_KEYS)]
    return "\n".join(lines)


RUN_PLOTS = ("reliability.png", "returns.png")
COMPARE_METRICS = HEADLINE


def check_plots(plots: str | None, names: Sequence[str], force: bool) -> None:
    """Before any evaluation: --plots is a folder (or can be one) and its figures may be written."""
    if plots is not None:
        folder = check_output_folder(plots, option="--plots")
        for name in names:
            check_output_file(folder / name, force, option="--plots")


def check_pairs_fit(dataset: str, n_pairs: int) -> None:
    """Refuse --pairs that cannot fit: both segments' steps as int64 indices and float64 rewards, and
    their observations and actions gathered as float32 twice (gather, then the model's input)."""
    from prefdata.common.memory import check_memory
    from prefdata.format import load

    with load(dataset) as ds:
        per_pair = 2 * ds.segment_length * (8 * (ds.obs_dim + ds.act_dim) + 16)
    check_memory(n_pairs * per_pair, f"--pairs {n_pairs}", "ask for fewer --pairs")


def write_run_plots(r: dict[str, Any], out_dir: Path, force: bool) -> list[Path]:
    from eval.plots import reliability_diagram, return_scatter

    name = f"{r['env']} {r['teacher']} / {r['method']} seed {r['seed']}"
    reliability, returns = (out_dir / n for n in RUN_PLOTS)
    return [reliability_diagram(r["reliability"], r["ece"], reliability, title=name, force=force),
            return_scatter(r["episodes"]["true_return"], r["episodes"]["pred_return"], r["spearman_episode"],
                           returns, title=name, force=force)]


def cmd_evaluate(args: argparse.Namespace) -> int:
    config = EvalConfig(**config_values(args, _EVAL_OPTIONS))
    check_plots(args.plots, RUN_PLOTS, args.force)
    check_pairs_fit(args.dataset, args.n_pairs)
    check_finished(args.run, args.epoch)  # the run folder, as reward_learning.load checks it, without PyTorch
    from eval.evaluation import evaluate  # PyTorch: after the checks that need none

    result = evaluate(args.run, args.dataset, config, epoch=args.epoch)
    if args.plots:
        result["plots"] = [str(p) for p in write_run_plots(result, Path(args.plots), args.force)]
    if args.json:
        print_json(result)
    else:
        print(format_result(result))
        for p in result.get("plots", []):
            print(f"wrote {p}")
    return 0


def evaluate_runs(runs: Sequence[str], config, progress: bool) -> list[dict[str, Any]]:
    """Evaluate each run on the dataset it was trained on (the path recorded in the run)."""
    from tqdm import tqdm

    from eval.evaluation import evaluate

    return [evaluate(run, None, config) for run in tqdm(runs, desc="evaluating runs", disable=not progress or not runs)]


def write_compare_plots(comparison: dict[str, Any], out_dir: Path, force: bool,
                        metrics: Sequence[str] = COMPARE_METRICS) -> list[Path]:
    import numpy as np

    from eval.plots import grouped_bars

    datasets = sorted({g["dataset"] for g in comparison["groups"]})
    methods = sorted({g["method"] for g in comparison["groups"]})
    paths = []
    for metric in metrics:
        mean, low, high = (np.full((len(datasets), len(methods)), np.nan) for _ in range(3))
        for g in comparison["groups"]:
            s = g["metrics"][metric]
            i, j = datasets.index(g["dataset"]), methods.index(g["method"])
            mean[i, j] = s["mean"]
            low[i, j] = s["mean"] - s["std"]
            high[i, j] = s["mean"] + s["std"]
        paths.append(grouped_bars(datasets, methods, mean, low, high, metric, out_dir / f"compare_{metric}.png",
                                  title=f"{metric}: mean ± std over seeds", force=force))
    return paths


def cmd_compare(args: argparse.Namespace) -> int:
    from eval.config import CompareConfig

    if not args.runs and not args.results:
        raise PrefDataError("compare: give run folders and/or --results FILE.jsonl")
    check_plots(args.plots, [f"compare_{m}.png" for m in COMPARE_METRICS], args.force)
    from eval.results_log import read_results_file

    compare = CompareConfig(**config_values(args, args.compare_fields, given_only=True))  # refused before any work
    results = [r for path in args.results for r in read_results_file(path)]
    config = EvalConfig(**config_values(args, _EVAL_OPTIONS))
    for run in args.runs:  # every run folder checked before the first is evaluated, without PyTorch
        check_finished(run)
    from eval.compare import compare_results, format_table

    results += evaluate_runs(args.runs, config, progress=not args.json)
    methods = sorted({str(r["method"]) for r in results if r.get("method") is not None})
    if args.baseline is not None and args.baseline not in methods:
        raise PrefDataError(f"--baseline {args.baseline}: no run has this method; the methods are {', '.join(methods)}")
    comparison = compare_results(results, compare)
    if args.plots:
        comparison["plots"] = [str(p) for p in write_compare_plots(comparison, Path(args.plots), args.force)]
    if args.json:
        print_json(comparison)
    else:
        print(format_table(comparison, COMPARE_METRICS))
        for p in comparison.get("plots", []):
            print(f"wrote {p}")
    return 0


_EVAL_OPTIONS = [f.name for f in fields(EvalConfig)]
"""EvalConfig's fields, each an option of both commands (``n_pairs`` as ``--pairs``)."""


def _common(p: argparse.ArgumentParser) -> None:
    add_config_options(p, EvalConfig, flags={"n_pairs": "--pairs"})
    p.add_argument("--plots", metavar="DIR", default=None, help="write PNG figures into DIR (a folder)")
    p.add_argument("--force", action="store_true", help="overwrite existing figures")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def build_evaluate_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="reward-eval", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Evaluate a learned reward on the held-out episodes of a dataset: Spearman/Pearson of "
                    "episode returns, per-step Spearman, pair accuracy against oracle and teacher labels, "
                    "calibration (ECE, NLL, Brier).",
        epilog="To compare runs over seeds: reward-eval compare RUN... (see reward-eval compare --help). The "
               "policy a reward trains offline (IQL): reward-eval policy RUN --dataset D --out DIR.\n\n"
               + example("reward-eval runs/walker-mcp --dataset datasets/walker-mistake.h5 --plots figures/walker-mcp"))
    p.add_argument("run", help="a run folder written by reward-train")
    p.add_argument("--dataset", required=True, help="dataset with held-out episodes (normally the training one)")
    p.add_argument("--epoch", type=positive_int, default=None,
                   help="evaluate the weights kept after this epoch (reward-train --save-every) instead of the final ones")
    _common(p)
    p.set_defaults(func=cmd_evaluate)
    return p


def build_compare_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="reward-eval compare",
        description="Evaluate runs (each on the dataset it was trained on) and aggregate over seeds by method "
                    "and dataset (env and teacher): mean, std, IQM, 95% percentile-bootstrap CIs, and paired "
                    "differences against the baseline method.",
        epilog=example("reward-eval compare runs/walker-pebble-s0 runs/walker-mcp-s0 --baseline none"))
    p.add_argument("runs", nargs="*", help="run folders written by reward-train")
    p.add_argument("--results", action="append", default=[], metavar="FILE.jsonl",
                   help="also read evaluation results, one JSON object a line (repeatable)")
    from eval.config import CompareConfig

    p.set_defaults(compare_fields=add_config_options(p, CompareConfig, skip=("metrics", "aggregate_metrics"), unset=True,
                                                     metavars={"baseline": "METHOD"}, order=("baseline",)))
    _common(p)
    p.set_defaults(func=cmd_compare)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "compare":
        return run_cli(build_compare_parser(), argv[1:])
    if argv and argv[0] == "policy":
        from eval.policy import build_parser

        return run_cli(build_parser(), argv[1:])
    return run_cli(build_evaluate_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
