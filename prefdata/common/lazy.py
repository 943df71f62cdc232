"""Names of a package imported on first use (PEP 562), so that a command that needs none of them
(a --help, a refusal, a report) does not import what they import (PyTorch, mostly)."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_names(package: str, home: dict[str, str]) -> Callable[[str], Any]:
    """The package's module-level ``__getattr__``: ``home`` maps each name to the module it lives in."""

    def __getattr__(name: str) -> Any:
        if name in home:
            return getattr(importlib.import_module(home[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
