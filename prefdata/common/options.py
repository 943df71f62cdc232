"""Command-line options from a config dataclass: the one way every command turns its config into flags.

Each field becomes ``--field-name``; its help is the docstring written under the field, its type comes
from the field's real annotation (``int``, ``float``, ``str``, ``bool``, ``tuple[int, ...]``, and any of
them ``| None``), so a config documented once is documented on the command line too.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import math
import sys
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from typing import Any

SEED_MAX = 2**63 - 1
"""Seeds are stored as HDF5 / JSON int64, so a larger one could not be recorded with the result."""


def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of dataclass ``cls``, by name, whitespace collapsed; a field a
    subclass redeclares takes the subclass's docstring, the others keep their base class's."""
    docs: dict[str, str] = {}
    for klass in reversed([k for k in cls.__mro__ if dataclasses.is_dataclass(k)]):
        definition = ast.parse(inspect.getsource(klass)).body[0]
        assert isinstance(definition, ast.ClassDef)
        body = definition.body
        docs.update({node.target.id: " ".join(str(nxt.value.value).split())
                     for node, nxt in zip(body, body[1:])
                     if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                     and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)})
    return docs


def number_type(cast: Callable, ok: Callable, requirement: str, noun: str = "a number") -> Callable:
    """An argparse type: ``cast`` the text, then require ``ok(value)`` (described by ``requirement``)."""

    def parse(text: str):
        try:
            value = cast(text)
        except (ValueError, OverflowError):
            raise argparse.ArgumentTypeError(f"expected {noun}, got {text!r}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"{requirement}, got {value}")
        return value

    return parse


positive_int = number_type(int, lambda v: v >= 1, "must be >= 1", "a whole number")
nonneg_int = number_type(int, lambda v: v >= 0, "must be >= 0", "a whole number")
seed_int = number_type(int, lambda v: 0 <= v <= SEED_MAX, "a seed must lie in [0, 2**63 - 1]", "a whole number")
positive_float = number_type(float, lambda v: v > 0 and math.isfinite(v), "must be a finite number > 0")
finite_float = number_type(float, math.isfinite, "must be a finite number")
unit_float = number_type(float, lambda v: 0.0 <= v < 1.0, "must lie in [0, 1)")


def _seconds(text: str) -> float:
    """``"90"`` (seconds), ``"45s"``, ``"90m"``, ``"2h30m"``, ``"1h15m30s"`` -> seconds."""
    import re

    parts = re.fullmatch(r"\s*(?:(\d+(?:\.\d+)?)h)?\s*(?:(\d+(?:\.\d+)?)m)?\s*(?:(\d+(?:\.\d+)?)s?)?\s*", text)
    if not text.strip() or parts is None or not any(parts.groups()):
        raise ValueError(text)
    h, m, s = (float(x) if x else 0.0 for x in parts.groups())
    return h * 3600 + m * 60 + s


duration_seconds = number_type(_seconds, lambda v: v >= 0 and math.isfinite(v), "must be >= 0",
                               "a duration such as 90m, 2h30m or 3600 (seconds)")


def widths(text: str) -> tuple[int, ...]:
    """``256,256`` -> (256, 256): layer widths, each >= 1."""
    try:
        out = tuple(int(w) for w in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated widths such as 256,256, got {text!r}") from None
    if min(out) < 1:
        raise argparse.ArgumentTypeError(f"widths must be >= 1, got {text!r}")
    return out


def _base_type(hint: Any) -> Any:
    """``int | None`` -> int; other hints unchanged."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return hint


def _parser_for(name: str, hint: Any) -> Callable:
    base = _base_type(hint)
    if base is int:
        return seed_int if name == "seed" or name.endswith("_seed") else positive_int
    if base is float:
        return finite_float
    if typing.get_origin(base) is tuple:
        return widths
    if base is str:
        return str
    raise TypeError(f"no command-line type for field {name!r} annotated {hint!r}")


def _hints(cls: type, names: list[str]) -> dict[str, Any]:
    """The real annotations of fields ``names``, evaluated one by one in the dataclass's module (a
    skipped field may name a type that module imports only for type checkers)."""
    scope = vars(sys.modules[cls.__module__])
    return {f.name: eval(f.type, scope) if isinstance(f.type, str) else f.type
            for f in dataclasses.fields(cls) if f.name in names}


def _metavar(flag: str, hint: Any) -> str:
    base = _base_type(hint)
    if base is int:
        return "N"
    if base is float:
        return "X"
    if typing.get_origin(base) is tuple:
        return "W,W"
    return flag.lstrip("-").upper().replace("-", "_")


def _shown(value: Any) -> str:
    return ",".join(map(str, value)) if isinstance(value, tuple) else str(value)


def add_config_options(parser: argparse.ArgumentParser | argparse._ArgumentGroup, cls: type, *,
                       skip: Iterable[str] = ("command",), order: Iterable[str] = (),
                       kinds: Mapping[str, Callable] | None = None, choices: Mapping[str, Iterable[str]] | None = None,
                       flags: Mapping[str, str] | None = None, aliases: Mapping[str, str] | None = None,
                       metavars: Mapping[str, str] | None = None, required: Iterable[str] = (),
                       unset: bool = False, default_label: str = "default") -> list[str]:
    """Add one option per field of dataclass ``cls`` to ``parser``; return the field names added.

    ``kinds``: a parser per field where the annotation alone is too loose (``nonneg_int``, ...);
    ``choices``: allowed values per field; ``metavars``: the placeholder shown; ``flags``: a flag other
    than ``--field-name``; ``aliases``: an old spelling per field, accepted but not shown; ``required``:
    fields the command line must give (whatever their dataclass default); ``order``: fields listed
    first in --help.
    ``unset``: every option defaults to None (the caller merges what was given over other settings,
    such as a preset) and the help names the dataclass default as ``(DEFAULT_LABEL: value)``.
    A ``bool`` field becomes ``--name`` / ``--no-name``. Required options and flags show no default.
    """
    kinds, choices, flags, aliases = dict(kinds or {}), dict(choices or {}), dict(flags or {}), dict(aliases or {})
    metavars = dict(metavars or {})
    docs = field_docs(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.name not in set(skip)]
    hints = _hints(cls, names)
    first = [n for n in order if n in names]
    names = first + [n for n in names if n not in first]
    defaults = {f.name: f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
                for f in dataclasses.fields(cls)}
    for name in names:
        flag = flags.get(name, "--" + name.replace("_", "-"))
        default = defaults[name]
        shown = ("" if default is None or default is dataclasses.MISSING or name in required
                 else f" ({default_label}: {_shown(default)})")
        help_text = docs.get(name, "") + ("" if hints[name] is bool and not unset else shown)
        base: dict[str, Any] = dict(dest=name, help=help_text.replace("%", "%%"))
        spec: dict[str, Any]
        if hints[name] is bool:
            spec = dict(action=argparse.BooleanOptionalAction, default=None if unset else default)
        else:
            spec = dict(type=kinds.get(name) or _parser_for(name, hints[name]), choices=choices.get(name),
                        default=None if unset or default is dataclasses.MISSING or name in required else default,
                        required=default is dataclasses.MISSING or name in required,
                        metavar=None if name in choices else metavars.get(name) or _metavar(flag, hints[name]))
        parser.add_argument(flag, **base, **spec)
        if name in aliases:
            parser.add_argument(aliases[name], **{**base, **spec, "help": argparse.SUPPRESS, "required": False})
    return names


def config_values(args: argparse.Namespace, names: Iterable[str], given_only: bool = False) -> dict[str, Any]:
    """The parsed values of fields ``names``; ``given_only``: only those not None (see ``unset``)."""
    values = {n: getattr(args, n) for n in names}
    return {k: v for k, v in values.items() if v is not None} if given_only else values
