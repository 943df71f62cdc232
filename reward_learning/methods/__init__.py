"""Reward-learning methods behind one interface (``reward_learning.methods.base.Method``), selected by
``reward-train DATA --method NAME[,key=value...]`` and composable with ``--mixup`` (MCP on top of any
of them). Each is one module; docs/methods.md lists them with their papers and defaults.

Methods are plug-ins (``prefdata.common.plugins``): the built-ins are entry points of the group
``reward_learning.methods`` in this project's ``pyproject.toml``, and a package installed beside it
adds one the same way (``examples/external-learner`` is the template). A method sees only the
``TrainingView`` its ``bind`` receives, as the built-ins do."""

from __future__ import annotations

from prefdata.common.errors import PrefDataError
from prefdata.common.plugins import Registry
from prefdata.common.spec import parse_spec
from reward_learning.methods.base import Method


def _check(name: str, obj: object) -> None:
    if not (isinstance(obj, type) and issubclass(obj, Method)):
        raise PrefDataError(f"reward learner {name!r} is {obj!r}, not a subclass of reward_learning.methods.base.Method")
    if obj.name != name:
        raise PrefDataError(f"reward learner {name!r}: its class {obj.__qualname__} is named {obj.name!r}; the entry "
                            "point's name and the class's name must agree")


METHODS: Registry[type[Method]] = Registry("reward_learning.methods", "pebble", _check)
"""Every installed method by its ``--method`` name (the built-ins first)."""


def parse_method(spec: str) -> Method:
    """A fresh method from ``NAME[,key=value...]`` (lower-cased), its settings checked and converted."""
    text = spec.lower() if isinstance(spec, str) else spec
    parsed = parse_spec(text, "method", "'pebble' or 'gce,q=0.7'", name_word="method name")
    if not parsed.name:
        raise PrefDataError(f"method: {spec!r} names no method; installed: {', '.join(METHODS.names())} (e.g. 'gce,q=0.7')")
    if parsed.name not in METHODS:
        raise PrefDataError(f"method: unknown method {parsed.name!r}; installed: {', '.join(METHODS.names())} "
                            "(e.g. 'gce,q=0.7')")
    return METHODS[parsed.name](parsed.options, text)
