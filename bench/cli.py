"""``reward-sweep GRID.toml [--engine local|ray] [--workers N]`` and ``reward-sweep status GRID.toml``.

Runs every cell of a grid (datasets x teachers x mixup settings x seeds x ...) that is not done yet,
and writes results.jsonl, table.md, table.json and the grid's plots under the sweep's folder.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import timedelta

from prefdata.common.cli import example, print_json, run_cli
from prefdata.common.options import add_config_options, duration_seconds
from prefdata.common.outputs import check_output_folder


@dataclass
class SweepArgs:
    """The options of ``reward-sweep``."""

    grid: str
    """The GRID.toml file (see docs/sweeps.md)."""
    engine: str = "local"
    """``local``: single-thread worker processes on this machine; ``ray``: Ray tasks on the cluster in
    RAY_ADDRESS, or on a local Ray instance when it is unset."""
    workers: int | None = None
    """Cells run at once (default: the CPUs this process may use; on Ray, as many as the cluster takes)."""
    out: str | None = None
    """The sweep's folder (default: [sweep] out in the grid, else runs/sweeps/NAME)."""
    json: bool = False
    """Print the final status as JSON."""
    drain_after: float | None = None
    """Start no cell once this long has passed since the sweep started (90m, 2h30m, 3600 seconds):
    the cells in flight finish and are recorded, the rest stay pending for the next run. For a
    machine or a scheduler's job that ends at a known time; a killed sweep loses its cells in flight."""


def _summary(grid, records) -> dict:
    from bench.run import counts

    return {"name": grid.name, "out": str(grid.out), "cells": len(grid.cells), **counts(records),
            "failed_cells": [{"label": r["label"], "stage": r.get("stage"), "error": r["error"]}
                             for r in records.values() if r["status"] == "failed"],
            "table": str(grid.out / "table.md")}


def _print(summary: dict, as_json: bool) -> None:
    if as_json:
        print_json(summary)
        return
    print(f"sweep {summary['name']}: {summary['cells']} cells, {summary['done']} done, "
          f"{summary['failed']} failed, {summary['pending']} pending ({summary['out']})")
    for f in summary["failed_cells"]:
        print(f"  failed {f['label']} ({f['stage']}): {f['error']}", file=sys.stderr)


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def cmd_run(args: argparse.Namespace) -> int:
    from bench.grid import read_grid
    from bench.run import run_sweep

    opts = SweepArgs(grid=args.grid, engine=args.engine, workers=args.workers, out=args.out, json=args.json,
                     drain_after=args.drain_after)
    grid = read_grid(opts.grid, out=opts.out)
    check_output_folder(grid.out)
    signal.signal(signal.SIGTERM, _interrupt)  # a scheduler's stop request: leave as on Ctrl-C
    deadline = None if opts.drain_after is None else time.monotonic() + opts.drain_after

    def drained() -> bool:
        return deadline is not None and time.monotonic() >= deadline

    try:
        records = run_sweep(grid, engine=opts.engine, workers=opts.workers, progress=not opts.json, stop=drained)
    except KeyboardInterrupt:
        print(f"interrupted; finished cells are kept in {grid.out}; run the same command to resume",
              file=sys.stderr)
        return 130
    summary = _summary(grid, records)
    summary["drained"] = bool(drained() and summary["pending"])
    _print(summary, opts.json)
    if summary["drained"] and not opts.json:
        print(f"--drain-after: no cell started after {timedelta(seconds=round(opts.drain_after or 0))}; "
              f"{summary['pending']} cells pending, run the same command to go on")
    if not opts.json:
        print(f"table: {summary['table']}")
    return 1 if summary["failed"] else 0


def cmd_status(args: argparse.Namespace) -> int:
    from bench.grid import read_grid
    from bench.reports.sweep import markdown, table
    from bench.run import load_records

    grid = read_grid(args.grid, out=args.out)
    records = load_records(grid)
    summary = _summary(grid, records)
    if args.json:
        summary["table"] = table(grid, records)
        print_json(summary)
    else:
        print(markdown(table(grid, records), records), end="")
        pending = [r["label"] for r in records.values() if r["status"] == "pending"]
        if pending:
            more = f", ... and {len(pending) - 10} more" if len(pending) > 10 else ""
            print(f"\nPending ({len(pending)}): " + ", ".join(pending[:10]) + more)
    return 0


def cmd_adopt(args: argparse.Namespace) -> int:
    from pathlib import Path

    from bench.grid import read_grid
    from bench.run import adopt_results, counts, load_records

    grid = read_grid(args.grid, out=args.out)
    check_output_folder(grid.out)
    n = adopt_results(grid, Path(args.log), rerun=args.rerun)
    summary = {**n, **counts(load_records(grid)), "cells": len(grid.cells), "out": str(grid.out)}
    if args.json:
        print_json(summary)
    else:
        print(f"adopted {n['adopted']} done cells from {args.log} ({n['already_done']} already done here, "
              f"{n['not_in_grid']} not in this grid"
              + (f", {n['left_to_rerun']} left to run again" if args.rerun else "")
              + f"); sweep {grid.name}: {summary['done']} of "
              f"{summary['cells']} cells done ({grid.out})")
    return 0


def _axis_value(text: str) -> tuple[str, str]:
    axis, sep, value = text.partition("=")
    if not sep or not axis.strip() or not value.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is not AXIS=VALUE (say learner=zero)")
    return axis.strip(), value.strip()


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("grid", metavar="GRID.toml", help="the grid file")
    p.add_argument("--out", default=None, metavar="DIR", help="the sweep's folder (default: [sweep] out, else runs/sweeps/NAME)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def build_run_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="reward-sweep",
        usage="%(prog)s [-h] [--version] GRID.toml [--engine {local,ray}] [--workers N] [--drain-after TIME]\n"
              "                    [--out DIR] [--json]\n"
              "       %(prog)s status GRID.toml [--out DIR] [--json]\n"
              "       %(prog)s adopt GRID.toml RESULTS.jsonl [--rerun AXIS=VALUE] [--out DIR] [--json]",
        description="Run the cells of a grid (datasets x teachers x mixup settings x seeds x ...) that are "
                    "not done yet, each a reward-model training run and its evaluation, and write "
                    "results.jsonl, table.md, table.json and plots in the sweep's folder. Run it again "
                    "after a kill to resume.\n\n'reward-sweep status GRID.toml' shows progress and the "
                    "table so far without running anything; 'reward-sweep adopt GRID.toml RESULTS.jsonl' marks "
                    "done the cells a results log from an earlier run records as done. Grid format: "
                    "docs/sweeps.md.",
        epilog=example("reward-sweep datasets/grids/beta-grid-small.toml --workers 2"))
    _add_common(p)
    add_config_options(p, SweepArgs, skip=("grid", "out", "json"), choices={"engine": ("local", "ray")},
                       kinds={"drain_after": duration_seconds}, metavars={"drain_after": "TIME"})
    p.set_defaults(func=cmd_run)
    return p


def build_status_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="reward-sweep status",
                                description="Show a sweep's cells (done, failed, pending) and its table so far.",
                                epilog=example("reward-sweep status datasets/grids/beta-grid-small.toml"))
    _add_common(p)
    p.set_defaults(func=cmd_status)
    return p


def build_adopt_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="reward-sweep adopt",
        description="Mark done the cells that a results log (results.jsonl, from an earlier run of the same "
                    "grid on another machine or checkout) records as done, so that the next run skips them. "
                    "Cells are matched by the content key of their whole config; cells already done here "
                    "are kept.",
        epilog=example("reward-sweep adopt datasets/grids/finetune-walker.toml "
                       "docs/results/online/finetune-walker/results.jsonl"))
    _add_common(p)
    p.add_argument("log", metavar="RESULTS.jsonl", help="the results log to adopt done cells from")
    p.add_argument("--rerun", action="append", default=[], type=_axis_value, metavar="AXIS=VALUE",
                   help="do not adopt the cells whose AXIS has VALUE (say learner=zero), so that the next run "
                        "trains them again: a check that their logged results reproduce (repeatable)")
    p.set_defaults(func=cmd_adopt)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "status":
        return run_cli(build_status_parser(), argv[1:])
    if argv and argv[0] == "adopt":
        return run_cli(build_adopt_parser(), argv[1:])
    return run_cli(build_run_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
