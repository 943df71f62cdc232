"""What every command line of the project shares: error handling, JSON output, teacher options."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from typing import Callable, Sequence

import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.teachers import Annotator, PRESETS, parse_teacher


def run_cli(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """Parse, dispatch to ``args.func(args)``, and turn user errors into one line and exit code 2.
    ``args.command_line`` is the command as typed, recorded in every output the command writes."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    args.command_line = shlex.join([parser.prog, *argv])
    func: Callable | None = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    try:
        return int(func(args) or 0)
    except PrefDataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; no partial output was kept", file=sys.stderr)
        return 130


def _default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def print_json(obj) -> None:
    print(json.dumps(obj, indent=2, sort_keys=False, default=_default))


def add_teacher_args(p: argparse.ArgumentParser, default: str | None = "oracle") -> None:
    p.add_argument("--teacher", default=default, metavar="SPEC",
                   help=f"simulated teacher: a preset ({', '.join(PRESETS)}), key=value pairs "
                        "(beta, gamma, eps_mistake, eps_skip, eps_equal), or a preset with overrides, "
                        "e.g. 'mistake,eps_mistake=0.2' or 'beta=1,gamma=0.9' (default: %(default)s)")
    p.add_argument("--annotator", action="append", default=None, metavar="[NAME=]SPEC",
                   help="add an annotator to a crowd (repeat); each is a teacher spec, optionally named "
                        "as 'alice:mistake'. Overrides --teacher")
    p.add_argument("--crowd", choices=("split", "all"), default="split",
                   help="with several annotators: 'split' gives each pair to one annotator, "
                        "'all' has every annotator label every pair (default: %(default)s)")


def annotators_from_args(args: argparse.Namespace) -> list[Annotator]:
    if args.annotator:
        out = []
        for k, item in enumerate(args.annotator):
            name, sep, spec = item.partition(":")
            if not sep:
                name, spec = f"annotator{k}-{item}", item
            out.append(Annotator(name=name, params=parse_teacher(spec)))
        return out
    if args.teacher is None:
        raise PrefDataError("no teacher given; use --teacher")
    params = parse_teacher(args.teacher)
    return [Annotator(name=params.name, params=params)]


def number_type(cast: Callable, ok: Callable, requirement: str, noun: str = "a number") -> Callable:
    """An argparse type: ``cast`` the text, then require ``ok(value)`` (described by ``requirement``)."""

    def parse(text: str):
        try:
            value = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {noun}, got {text!r}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"{requirement}, got {value}")
        return value

    return parse


positive_int = number_type(int, lambda v: v >= 1, "must be >= 1", "a whole number")
nonneg_int = number_type(int, lambda v: v >= 0, "must be >= 0", "a whole number")
positive_float = number_type(float, lambda v: v > 0, "must be > 0")
unit_float = number_type(float, lambda v: 0.0 <= v < 1.0, "must lie in [0, 1)")
