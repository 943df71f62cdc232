"""What every command line of the project shares: error handling, JSON output, the version flag and
the example that ends every --help. (Teacher options live beside the teachers, prefdata.teachers.)"""

from __future__ import annotations

import argparse
import errno
import functools
import json
import os
import shlex
import sys
import textwrap
from collections.abc import Callable, Iterator, Sequence
from typing import NoReturn

import numpy as np

from prefdata.common.errors import NO_ROOM, PrefDataError
from prefdata.common.options import finite_float, nonneg_int, number_type, positive_float, positive_int, seed_int, unit_float  # noqa: F401
from prefdata.common.version import __version__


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
        return e.exit_code
    except BrokenPipeError:
        # The reader went away (``prefdata info x | head``): what it wanted was printed. Point stdout
        # at /dev/null so that the interpreter's final flush does not fail a second time.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as e:
        # A full disk or a name the file system refuses, wherever the write was: one line. The
        # writers' temporaries are gone already (prefdata.common.atomic removes them on any error).
        if e.errno in NO_ROOM:
            where = f" writing {e.filename}" if e.filename else ""
            print(f"error: no room on the file system{where} ({e.strerror}); nothing half-written was kept",
                  file=sys.stderr)
            return 1
        if e.errno == errno.ENAMETOOLONG:
            name = os.fsdecode(e.filename) if e.filename is not None else "a path"
            shown = name if len(name) <= 60 else f"{name[:40]}...{name[-12:]}"
            print(f"error: {shown}: a name in this path is longer than the file system allows", file=sys.stderr)
            return 2
        raise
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
