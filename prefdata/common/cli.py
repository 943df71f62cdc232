"""What every command line of the project shares: error handling, JSON output, teacher options,
the version flag and the example that ends every --help."""

from __future__ import annotations

import argparse
import functools
import json
import os
import shlex
import sys
import textwrap
from typing import Callable, Iterator, NoReturn, Sequence

import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.common.version import __version__
from prefdata.common.options import (finite_float, nonneg_int, number_type, positive_float, positive_int,  # noqa: F401
                                     seed_int, unit_float)
from prefdata.teachers import Annotator, PRESETS, parse_teacher


class HelpFormatter(argparse.HelpFormatter):
    """Fills each paragraph of a description or epilog on its own and keeps indented lines as
    written: format lists stay aligned and the closing example stays one line a user can copy."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        return "\n".join(indent + line if line[:1].isspace() or not line else
                         textwrap.fill(line, width, initial_indent=indent, subsequent_indent=indent)
                         for line in text.splitlines())


def _parsers(parser: argparse.ArgumentParser) -> Iterator[argparse.ArgumentParser]:
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _parsers(sub)


def _usage_error(parser: argparse.ArgumentParser, message: str) -> NoReturn:
    """argparse's usage errors as one line (its default prints the whole usage first)."""
    print(f"{parser.prog}: error: {message} (see {parser.prog} --help)", file=sys.stderr)
    sys.exit(2)


def run_cli(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """Parse, dispatch to ``args.func(args)``, and turn user errors into one line and exit code 2.
    ``args.command_line`` is the command as typed, recorded in every output the command writes.
    Every command and subcommand gets ``--version`` and the same help layout here."""
    argv = sys.argv[1:] if argv is None else list(argv)
    for p in _parsers(parser):
        p.formatter_class = HelpFormatter
        p.error = functools.partial(_usage_error, p)  # type: ignore[method-assign]
    add_version(parser)
    args = parser.parse_args(argv)
    args.command_line = shlex.join([parser.prog, *argv])
    func: Callable | None = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    try:
        code = int(func(args) or 0)
        sys.stdout.flush()  # inside the try: a closed pipe shows up here, not at interpreter exit
        return code
    except PrefDataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader went away (``prefdata info x | head``): what it wanted was printed. Point stdout
        # at /dev/null so that the interpreter's final flush does not fail a second time.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print("interrupted; no partial output was kept", file=sys.stderr)
        return 130


def add_version(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--version", action="version", version=f"{parser.prog.split()[0]} (prefdata) {__version__}")


def example(command: str) -> str:
    """The epilog that ends a command's --help: one command that runs as written."""
    return f"example:\n  {command}"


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
                        "e.g. 'mistake,eps_mistake=0.2' or 'beta=1,gamma=0.9'"
                        + ("" if default is None else " (default: %(default)s)"))
    p.add_argument("--annotator", action="append", default=None, metavar="[NAME:]SPEC",
                   help="add an annotator to a crowd (repeat); each is a teacher spec, optionally named "
                        "as 'alice:mistake'; names must differ. Overrides --teacher")
    p.add_argument("--crowd", choices=("split", "all"), default="split",
                   help="with several annotators: 'split' gives each pair to one annotator, "
                        "'all' has every annotator label every pair (default: %(default)s)")


def annotators_from_args(args: argparse.Namespace) -> list[Annotator]:
    if args.annotator:
        out: list[Annotator] = []
        for k, item in enumerate(args.annotator):
            name, sep, spec = item.partition(":")
            if not sep:
                name, spec = f"annotator{k}-{item}", item
            if any(a.name == name for a in out):
                raise PrefDataError(f"--annotator: the name {name!r} is given twice; every annotator needs its own")
            out.append(Annotator(name=name, params=parse_teacher(spec)))
        return out
    if args.teacher is None:
        raise PrefDataError("no teacher given; use --teacher")
    params = parse_teacher(args.teacher)
    return [Annotator(name=params.name, params=params)]
