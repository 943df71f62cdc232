"""Modules that moved: importing one by its old name fails with an error naming where it lives now.

A package lists its moved submodules once and calls ``announce_moves``; ``import eval.online.finetune``
or ``python -m eval.sweep.robustness_report`` then ends in one ``ModuleNotFoundError`` whose message
names the new module, instead of a bare "No module named ...". The finder is consulted last, so it
never shadows a module that exists.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from importlib.abc import MetaPathFinder
from importlib.machinery import ModuleSpec
from types import ModuleType


class MovedModules(MetaPathFinder):
    """``{old name: new name}``; a submodule ``old.x`` of a moved package is reported as ``new.x``,
    by the longest old name that matches."""

    def __init__(self, moves: Mapping[str, str]):
        self.moves = dict(moves)

    def new_name(self, fullname: str) -> str | None:
        for old in sorted(self.moves, key=len, reverse=True):
            if fullname == old or fullname.startswith(old + "."):
                return self.moves[old] + fullname[len(old):]
        return None

    def find_spec(self, fullname: str, path: Sequence[str] | None = None,
                  target: ModuleType | None = None) -> ModuleSpec | None:
        new = self.new_name(fullname)
        if new is None:
            return None
        # ``import old.pkg.mod`` asks for ``old.pkg`` first: name the moves of its modules there too
        inside = [f"{old} is {self.moves[old]}" for old in self.moves if old.startswith(fullname + ".")]
        more = f" ({'; '.join(inside)})" if inside else ""
        raise ModuleNotFoundError(f"{fullname} has moved: it is now {new}{more}", name=fullname)


def announce_moves(moves: Mapping[str, str]) -> None:
    """Install (once per mapping) the finder that names the new home of each moved module."""
    for finder in sys.meta_path:
        if isinstance(finder, MovedModules) and finder.moves == dict(moves):
            return
    sys.meta_path.append(MovedModules(moves))
