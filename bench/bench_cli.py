"""``reward-bench SUITE --learner SPEC --out DIR``: the command line of ``bench.suite``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from prefdata.common.cli import example, positive_int, print_json, run_cli
from prefdata.common.outputs import check_output_folder


def build_parser() -> argparse.ArgumentParser:
    from bench.suite import SUITES

    suites = "\n".join(f"  {name:<7} {s.what}" for name, s in SUITES.items())
    p = argparse.ArgumentParser(
        prog="reward-bench",
        description="Score a reward learner (a built-in --method, or one installed from outside as a plug-in) "
                    "against the committed baselines: regenerate the suite's datasets and check them against "
                    "the committed sha256, train and judge the learner's cells (resumable: run the same "
                    "command again), pair them by task, corruption and seed with every committed learner's "
                    "cells (bootstrap intervals, Wilcoxon, Holm) and write DIR/report.md and report.json.\n"
                    f"suites:\n{suites}",
        epilog=example("reward-bench quick --learner mcp --out runs/bench-mcp"))
    p.add_argument("suite", choices=list(SUITES), metavar="SUITE", help=f"one of: {', '.join(SUITES)}")
    p.add_argument("--learner", required=True, metavar="SPEC",
                   help="METHOD[,key=value...][+MIXUP], as a robustness grid's learner axis takes it "
                        "(pebble, mcp, gce,q=0.7, disagree, ...)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder of the learner's cells and the report")
    p.add_argument("--seeds", type=positive_int, default=None, metavar="N", help="only the suite's first N seeds")
    p.add_argument("--teacher", action="append", default=None, metavar="T",
                   help="only this one of the suite's corruptions (repeat for several; default: all of them)")
    p.add_argument("--engine", choices=("local", "ray"), default="local", help="as reward-sweep's (default: local)")
    p.add_argument("--workers", type=positive_int, default=None, help="local engine: worker processes")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=cmd_bench)
    return p


def cmd_bench(args: argparse.Namespace) -> int:
    from bench.suite import report_markdown, run_bench

    out = check_output_folder(args.out)
    report = run_bench(args.suite, args.learner, Path(out), seeds=args.seeds, engine=args.engine,
                       workers=args.workers, progress=not args.json, command=args.command_line,
                       teachers=None if args.teacher is None else tuple(args.teacher))
    if args.json:
        print_json(report)
    else:
        print(report_markdown(report), end="")
        print(f"report: {Path(out) / 'report.md'}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_cli(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
