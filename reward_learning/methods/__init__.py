"""Reward-learning methods behind one interface (``reward_learning.methods.base.Method``), selected by
``reward-train DATA --method NAME[,key=value...]`` and composable with ``--mixup`` (MCP on top of any
of them). Each is one module; docs/methods.md lists them with their papers and defaults."""

from __future__ import annotations

from prefdata.common.errors import PrefDataError
from prefdata.common.spec import parse_spec
from reward_learning.methods.base import Method
from reward_learning.methods.coteach import Coteach
from reward_learning.methods.forward import Forward
from reward_learning.methods.gce import Gce
from reward_learning.methods.rime import Rime
from reward_learning.methods.sce import Sce
from reward_learning.methods.smooth import Smooth
from reward_learning.methods.surf import Surf

METHODS: dict[str, type[Method]] = {cls.name: cls for cls in (Method, Surf, Smooth, Gce, Sce, Forward, Coteach, Rime)}
"""Every method by its ``--method`` name."""


def parse_method(spec: str) -> Method:
    """A fresh method from ``NAME[,key=value...]`` (lower-cased), its settings checked and converted."""
    text = spec.lower() if isinstance(spec, str) else spec
    parsed = parse_spec(text, "method", "'pebble' or 'gce,q=0.7'", name_word="method name")
    if parsed.name not in METHODS:
        what = f"unknown method {parsed.name!r}" if parsed.name else f"{spec!r} names no method"
        raise PrefDataError(f"method: {what}; known: {', '.join(METHODS)} (e.g. 'gce,q=0.7')")
    return METHODS[parsed.name](parsed.options, text)
