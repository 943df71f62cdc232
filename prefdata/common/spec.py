"""The one grammar of the project's option strings: ``[NAME,]key=value,key=value``.

Teacher specs (``mistake,eps_mistake=0.2``), ``--mixup`` (``beta=8,mode=both``) and ``--method``
(``coteach,forget=0.2``, ``surf,mu=4,tau=0.99``) all read through ``parse_spec``; each caller then
checks the name and the keys it knows, and converts every number with ``value``, the one value parser
of the grammar, naming itself in errors. Each spec is parsed once, where it enters (a config's
construction), into a resolved object (``TeacherParams``, ``MixupSpec``, a ``Method``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from prefdata.common.errors import PrefDataError


@dataclass(frozen=True)
class Spec:
    """A split option string: the bare word (a preset or method name), if any, and the key=value items
    in the order given."""

    name: str | None
    options: dict[str, str] = field(default_factory=dict)


def parse_spec(spec: str, what: str, example: str, name_word: str = "name") -> Spec:
    """Split ``spec`` into at most one bare word and ``key=value`` items (whitespace around items,
    keys and values is ignored). ``what`` prefixes every error; ``example`` completes the message of
    an empty spec; ``name_word`` says what the bare word is (a 'preset', a 'method').

    Refused, with one line naming the problem: an empty spec or item, ``key=`` without a value,
    ``=value`` without a key, a key given twice, two bare words."""
    if not isinstance(spec, str) or not spec.strip():
        raise PrefDataError(f"{what}: empty spec; use e.g. {example}")
    name: str | None = None
    options: dict[str, str] = {}
    for item in spec.split(","):
        key, sep, value = (s.strip() for s in item.partition("="))
        if not sep:
            if not key:
                raise PrefDataError(f"{what}: empty item in {spec!r}")
            if name is not None:
                raise PrefDataError(f"{what}: more than one {name_word} in {spec!r} ({name!r} and {key!r})")
            name = key
            continue
        if not key or not value:
            raise PrefDataError(f"{what}: expected key=value in {spec!r}, got {item.strip()!r}")
        if key in options:
            raise PrefDataError(f"{what}: {key!r} given twice in {spec!r}")
        options[key] = value
    return Spec(name, options)


def unknown_option(what: str, key: str, spec: str, known: tuple[str, ...] | list[str]) -> PrefDataError:
    """The error for a key the caller does not know, listing those it does."""
    return PrefDataError(f"{what}: unknown option {key!r} in {spec!r} (known: {', '.join(known) or 'none'})")


def value(what: str, key: str, text: str, kind: type = float, *, low: float | None = None, high: float | None = None,
          low_open: bool = False, high_open: bool = False, words: Mapping[str, Any] | None = None) -> Any:
    """The value of the item ``key=text``: what one of ``words`` stands for (a word such as 'auto',
    case-insensitive), else an ``int`` or a finite ``float`` (``kind``) in [low, high] (an end not
    checked where None, excluded where ``*_open``). Anything else is a one-line error starting with
    ``what``, such as ``method gce: q must lie in (0, 1], got '2'``."""
    words = words or {}
    if text.strip().lower() in words:
        return words[text.strip().lower()]
    noun = "an integer" if kind is int else "a number"
    try:
        v = kind(text)
    except ValueError:
        v = None
    if v is None or not math.isfinite(v):
        alternatives = "".join(f" or {w!r}" for w in words)
        raise PrefDataError(f"{what}: {key} must be {noun}{alternatives}, got {text!r}")
    below = low is not None and (v <= low if low_open else v < low)
    above = high is not None and (v >= high if high_open else v > high)
    if below or above:
        if low is not None and high is not None:
            bound = f"lie in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        elif low is not None:
            bound = f"be {'>' if low_open else '>='} {low:g}"
        else:
            bound = f"be {'<' if high_open else '<='} {high:g}"
        raise PrefDataError(f"{what}: {key} must {bound}, got {text!r}")
    return v
