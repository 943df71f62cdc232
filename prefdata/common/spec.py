"""The one grammar of the project's option strings: ``[NAME,]key=value,key=value``.

Teacher specs (``mistake,eps_mistake=0.2``), ``--mixup`` (``beta=8,mode=both``), ``--surf``
(``mu=4,tau=0.99``) and ``--method`` (``coteach,forget=0.2``) all read through ``parse_spec``; each
caller then checks the name and the keys it knows and converts the values, naming itself in errors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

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
