"""The human-labelling commands: ``pairs``, ``annotate``, ``collect`` and ``agreement``."""

from __future__ import annotations

import argparse
from dataclasses import fields

from prefdata.annotate.config import AnnotateConfig
from prefdata.common.cli import example, nonneg_int, print_json
from prefdata.common.errors import PrefDataError
from prefdata.common.options import add_config_options, config_values
from prefdata.common.outputs import check_output_file
from prefdata.info import report_written
from prefdata.teachers import add_teacher_args, annotators_from_args

_INSTALL = "pip install 'prefdata[annotate]'"
_ANNOTATE_OPTIONS = [f.name for f in fields(AnnotateConfig) if f.name not in ("dataset", "token")]
"""AnnotateConfig's fields that are options of ``prefdata annotate`` (the dataset is its argument)."""


def _need(module: str) -> None:
    import importlib.util

    if importlib.util.find_spec(module) is None:
        raise PrefDataError(f"this command needs the optional package {module!r}: {_INSTALL}")


def cmd_pairs(args: argparse.Namespace) -> int:
    from prefdata.annotate.queries import PairsConfig, make_pairs
    from prefdata.cli import check_generation_fits
    from prefdata.sources import is_simulator, resolve

    no_teacher = not args.annotator and args.teacher == "none"
    annotators = [] if no_teacher else annotators_from_args(args)
    config = PairsConfig(**config_values(args, args.config_fields), annotators=annotators, crowd_mode=args.crowd,
                         command=args.command_line)
    if not is_simulator(args.env):
        raise PrefDataError(f"--env {args.env}: its episodes record no physics, so `prefdata annotate` could not "
                            "show them; use a simulator env (walker, cheetah, door-open, ...)")
    out = check_output_file(args.out, args.force)
    source = resolve(args.env)
    check_generation_fits(source, config)
    path = make_pairs(source, config, out, force=args.force, progress=not args.json)
    return report_written(path, args.json)


def cmd_annotate(args: argparse.Namespace) -> int:
    # The GL backend is chosen when MuJoCo is first imported; render.py sets the default first.
    import prefdata.annotate.render  # noqa: F401

    _need("flask")
    from prefdata.annotate.server import serve

    config = AnnotateConfig(dataset=args.dataset, **config_values(args, _ANNOTATE_OPTIONS))
    try:
        serve(config)
    except KeyboardInterrupt:
        print("stopped; every answer given is saved")
    return 0


def cmd_collect(args: argparse.Namespace) -> int:
    from prefdata.annotate.collect import collect

    path = collect(args.dataset, check_output_file(args.out, args.force), annotators=args.annotator,
                   force=args.force, command=args.command_line)
    return report_written(path, args.json)


def cmd_agreement(args: argparse.Namespace) -> int:
    _need("statsmodels")
    from prefdata.annotate.agreement import agreement, format_report

    report = agreement(args.dataset)
    print_json(report) if args.json else print(format_report(report))
    return 0


def register(sub) -> None:
    from prefdata.annotate.queries import PairsConfig

    p = sub.add_parser("pairs", help="make queries (segment pairs) for people to label",
                       description="Collect a segment pool from an env and sample pairs of segments as queries "
                                   "for `prefdata annotate`. With --teacher none they carry no labels; with a "
                                   "simulated teacher its labels are stored beside them for comparison.",
                       epilog=example("prefdata pairs --env walker --n 100 --out q.h5"))
    p.add_argument("--env", required=True, help="a simulator environment whose rollouts record physics (walker, ...)")
    add_teacher_args(p, default="none")
    p.set_defaults(config_fields=add_config_options(
        p, PairsConfig, skip=("command", "annotators", "crowd_mode", "query", "reward_run", "candidates_factor"),
        order=("n_pairs",), flags={"n_pairs": "--n", "n_pool_episodes": "--episodes", "n_heldout": "--heldout"},
        kinds={"n_heldout": nonneg_int}))
    p.add_argument("--out", required=True, help="output file")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_pairs)

    a = sub.add_parser("annotate", help="label a dataset's queries on a local web page",
                       description="Serve a local web page showing each query's two segments as clips side by "
                                   "side; answer with the buttons or keys (left, right, equal, skip, undo). Every "
                                   "answer is saved at once to DATASET.annotations/NAME.jsonl; stopping and "
                                   "starting again resumes where you stopped.",
                       epilog=example("prefdata annotate q.h5 --annotator alice"))
    a.add_argument("dataset", help="a dataset with physics in its pool (from `prefdata pairs` or `generate`)")
    add_config_options(a, AnnotateConfig, skip=("dataset", "token"), kinds={"port": nonneg_int, "ahead": nonneg_int},
                       metavars={"annotator": "NAME", "subset": "K/N", "host": "HOST"})
    a.set_defaults(func=cmd_annotate)

    c = sub.add_parser("collect", help="turn people's answers into a labelled dataset",
                       description="Write a dataset of our format with one pair row per (query, annotator) "
                                   "answer (skips left out), for reward-train --annotators.",
                       epilog=example("prefdata collect q.h5 --out labelled.h5"))
    c.add_argument("dataset", help="the dataset that was annotated")
    c.add_argument("--out", required=True, help="output file")
    c.add_argument("--annotator", action="append", default=None, metavar="NAME",
                   help="only these annotators (repeat; default: all with answers)")
    c.add_argument("--force", action="store_true", help="overwrite an existing output file")
    c.add_argument("--json", action="store_true", help="print the summary as JSON")
    c.set_defaults(func=cmd_collect)

    g = sub.add_parser("agreement", help="agreement between annotators and with the oracle",
                       description="Cohen's kappa between every two raters, Fleiss' kappa among the people, and "
                                   "each rater and the people's majority against the oracle (true rewards).",
                       epilog=example("prefdata agreement labelled.h5"))
    g.add_argument("dataset", help="an annotated dataset, a collected one, or any labelled dataset")
    g.add_argument("--json", action="store_true", help="print as JSON")
    g.set_defaults(func=cmd_agreement)
