"""The ``prefdata`` command: generate, info, validate, relabel, and the commands other modules add.

Each subcommand lives beside the code it drives; modules in ``COMMAND_MODULES`` expose
``register(subparsers)`` and are imported only when the command line is built.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from pathlib import Path

from prefdata.common.cli import example, nonneg_int, print_json, run_cli, seed_int
from prefdata.common.errors import PrefDataError
from prefdata.common.options import add_config_options, config_values
from prefdata.common.outputs import check_output_file
from prefdata.info import report_written
from prefdata.teachers import add_teacher_args, annotators_from_args

COMMAND_MODULES: list[str] = ["prefdata.importers.cli", "prefdata.annotate.commands", "prefdata.train_policy"]


def default_output(env: str, teacher: str, n: int, seed: int) -> Path:
    safe = "".join(c if c.isalnum() or c in "-_.=" else "_" for c in teacher)
    return Path("datasets") / f"{env.replace(':', '_').replace('/', '_')}-{safe}-n{n}-seed{seed}.h5"


def cmd_generate(args: argparse.Namespace) -> int:
    from prefdata.generate import GenerateConfig, generate
    from prefdata.sources import is_simulator, resolve

    annotators = annotators_from_args(args)
    config = GenerateConfig(**config_values(args, args.config_fields), annotators=annotators, crowd_mode=args.crowd,
                            command=args.command_line)
    spec = args.env if args.env is not None else args.source
    if not spec or not spec.strip():
        raise PrefDataError("--env is empty; give a task name (walker, cheetah, door-open, ...) or --source KIND:PATH")
    teacher = args.teacher if not args.annotator else "crowd"
    out = check_output_file(default_output(spec, teacher, config.n_pairs, config.seed) if args.out is None else args.out,
                            args.force)
    if args.pool_mix != "uniform" and not is_simulator(spec):
        raise PrefDataError(f"--pool-mix {args.pool_mix} mixes the policy zoo's snapshots; {spec} is not a simulator task")
    source = resolve(spec, **({} if args.pool_mix == "uniform" else {"mix": args.pool_mix}))
    check_generation_fits(source, config)
    path = generate(source, config, out, force=args.force, progress=not args.json)
    return report_written(path, args.json)


def check_generation_fits(source, config) -> None:
    """Refuse a generation whose episodes and pairs cannot fit in memory (prefdata.common.memory)."""
    from prefdata.common.memory import check_memory, episodes_bytes, pairs_bytes

    n_pool = config.n_pool_episodes or getattr(source, "default_pool_episodes", 20)
    H = config.segment_length or source.default_segment_length
    # the arrays, and the file's image built in memory before it is written (at most their size: compressed)
    needed = 2 * (episodes_bytes(n_pool + config.n_heldout, source.episode_length, source.obs_dim, source.act_dim)
                  + pairs_bytes(config.n_pairs, H))
    check_memory(needed, f"{n_pool} pool and {config.n_heldout} held-out episodes of {source.episode_length} "
                 f"steps with {config.n_pairs} pairs", "ask for fewer with --n, --episodes or --heldout")


def cmd_info(args: argparse.Namespace) -> int:
    from prefdata.importers import load
    from prefdata.info import format_summary, summarize

    with load(args.path) as ds:
        info = summarize(ds)
        if args.attrs:
            info["attrs"] = ds.attrs
    print_json(info) if args.json else print(format_summary(info))
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    from prefdata.validate import is_error, validate

    problems = validate(args.path)
    errors = [p for p in problems if is_error(p)]
    if args.json:
        print_json({"path": args.path, "valid": not errors, "problems": problems})
    else:
        if errors:
            print(f"{args.path}: {len(errors)} problem(s)", file=sys.stderr)
        for p in problems:
            print(f"  - {p}", file=sys.stderr)
        if not errors:
            print(f"{args.path}: valid")
    return 1 if errors else 0


def cmd_relabel(args: argparse.Namespace) -> int:
    from prefdata.relabel import relabel

    check_output_file(args.out, args.force)
    path = relabel(args.input, args.out, annotators_from_args(args), seed=args.seed, crowd_mode=args.crowd,
                   command=args.command_line, force=args.force)
    return report_written(path, args.json)


def _add_generate(sub: argparse._SubParsersAction) -> None:
    from prefdata.generate import GenerateConfig
    from prefdata.queries import QUERY_METHODS
    from prefdata.rollouts import POOL_MIXES

    g = sub.add_parser("generate", help="collect episodes, cut segment pairs, label them, write a dataset",
                       description="Collect a segment pool and held-out episodes from an env, sample pairs "
                                   "uniformly, label them with a simulated teacher and write an HDF5 dataset.",
                       epilog=example("prefdata generate --env walker --teacher mistake --n 1000 --out walker.h5"))
    where = g.add_mutually_exclusive_group(required=True)
    where.add_argument("--env", help="environment: synthetic, walker, cheetah, quadruped, window-open, "
                                               "door-unlock, button-press, door-open, drawer-open, sweep-into "
                                               "(full ids accepted), or KIND:SOURCE for offline data")
    where.add_argument("--source", help="offline episodes instead of an env: minari:ID_OR_PATH or d4rl:PATH "
                                        "(pool / held-out split: docs/importers.md)")
    add_teacher_args(g)
    g.set_defaults(config_fields=add_config_options(
        g, GenerateConfig, skip=("command", "annotators", "crowd_mode"), order=("n_pairs",),
        flags={"n_pairs": "--n", "n_pool_episodes": "--episodes", "n_heldout": "--heldout"},
        kinds={"n_heldout": nonneg_int}, choices={"query": QUERY_METHODS}, metavars={"reward_run": "RUN"}))
    g.add_argument("--pool-mix", choices=POOL_MIXES, default="uniform",
                   help="how the pool's episodes share the zoo's behaviours: uniform (all in turn), medium-replay "
                        "(random and the snapshots at most half as good as the best), medium-replay+expert (the "
                        "same, every tenth episode from the best snapshot), medium+expert (one medium snapshot, the best "
                        "at most half as good as the best, and every tenth episode from the best); docs/pools.md "
                        "(default: %(default)s)")
    g.add_argument("--out", default=None, help="output file (default: datasets/ENV-TEACHER-nN-seedS.h5)")
    g.add_argument("--force", action="store_true", help="overwrite an existing output file")
    g.add_argument("--json", action="store_true", help="print the summary as JSON")
    g.set_defaults(func=cmd_generate)


def _add_inspect(sub: argparse._SubParsersAction) -> None:
    i = sub.add_parser("info", help="summary of a dataset", description="Print a dataset's summary.",
                       epilog=example("prefdata info walker.h5 --json"))
    i.add_argument("path", help="a prefdata dataset file")
    i.add_argument("--json", action="store_true", help="print as JSON")
    i.add_argument("--attrs", action="store_true", help="include every file attribute")
    i.set_defaults(func=cmd_info)

    v = sub.add_parser("validate", help="check a dataset and name every problem",
                       description="Check a dataset file; exit 1 and list every problem if it is invalid.",
                       epilog=example("prefdata validate walker.h5"))
    v.add_argument("path", help="a prefdata dataset file")
    v.add_argument("--json", action="store_true", help="print as JSON")
    v.set_defaults(func=cmd_validate)


def _add_relabel(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("relabel", help="label the same queries with another teacher",
                       description="Write a new dataset with the same pool and queries, labelled by another "
                                   "teacher, so that corruptions can be compared on identical segments.",
                       epilog=example("prefdata relabel walker.h5 --teacher equal --out walker-equal.h5"))
    r.add_argument("input", help="the dataset whose queries are labelled again (it needs true rewards)")
    add_teacher_args(r, default=None)
    r.add_argument("--out", required=True, help="output file")
    r.add_argument("--seed", type=seed_int, default=0, help="seed of the teacher's draws (default: %(default)s)")
    r.add_argument("--force", action="store_true", help="overwrite an existing output file")
    r.add_argument("--json", action="store_true", help="print the summary as JSON")
    r.set_defaults(func=cmd_relabel)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="prefdata", description="Offline preference datasets for preference-based RL: "
                                     "generate, inspect, relabel, import, export and label them by hand.",
                                     epilog=example("prefdata generate --env walker --teacher mistake --n 1000 "
                                                    "--out walker.h5"))
    sub = parser.add_subparsers(metavar="COMMAND")
    _add_generate(sub)
    _add_inspect(sub)
    _add_relabel(sub)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return run_cli(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
