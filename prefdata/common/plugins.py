"""Plug-ins by entry point: one registry per kind, the built-ins registered the same way.

A package adds a reward learner, a teacher corruption or a dataset importer by naming it in its own
``pyproject.toml``, with nothing in this repository changed::

    [project.entry-points."reward_learning.methods"]
    disagree = "my_package.learner:Disagree"

This project's built-ins are entry points of the same groups in its own ``pyproject.toml``. A
registry lists names without importing anything; a plug-in is imported when it is first asked for,
so one broken plug-in breaks only the commands that use it, with one line naming it and its
distribution. Two distributions claiming one name is an error naming both.

Groups (``GROUPS``): ``reward_learning.methods`` (a ``reward_learning.methods.base.Method``
subclass whose ``name`` is the entry point's), ``prefdata.corruptions`` (a
``prefdata.teachers.Corruption``), ``prefdata.importers`` (a ``prefdata.importers.interface.Storage``
subclass whose ``name`` is the entry point's), ``eval.metrics`` (an ``eval.registry.Metric`` or a
tuple of them: a bundle, loaded together, whose metrics keep their own names).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from importlib import metadata
from typing import Generic, TypeVar

from prefdata.common.errors import PrefDataError

T = TypeVar("T")

GROUPS = {"reward_learning.methods": "reward learner", "prefdata.corruptions": "teacher corruption",
          "prefdata.importers": "dataset importer", "eval.metrics": "metric plug-in"}
"""Every plug-in group and what one of its entries is."""


class Registry(Mapping[str, T], Generic[T]):
    """The plug-ins of one entry-point ``group`` by name, loaded on first use. ``check(name, obj)``
    raises PrefDataError where a loaded object is not a plug-in of this kind; ``builtin`` is the name
    of one built-in, whose absence means the installed metadata predates the registry."""

    def __init__(self, group: str, builtin: str, check: Callable[[str, object], None] | None = None):
        self.group, self.kind, self.builtin, self._check = group, GROUPS[group], builtin, check
        self._points: dict[str, metadata.EntryPoint] | None = None
        self._loaded: dict[str, T] = {}
        self._extra: dict[str, T] = {}

    def _entry_points(self) -> dict[str, metadata.EntryPoint]:
        if self._points is None:
            points: dict[str, metadata.EntryPoint] = {}
            for ep in metadata.entry_points(group=self.group):
                if ep.name in points and points[ep.name].value != ep.value:
                    raise PrefDataError(f"{self.group}: two plug-ins are named {ep.name!r}: {points[ep.name].value} "
                                        f"({_dist(points[ep.name])}) and {ep.value} ({_dist(ep)}); uninstall one")
                points[ep.name] = ep
            if self.builtin not in points:
                raise PrefDataError(f"{self.group}: the built-in {self.kind}s are not registered: this installation's "
                                    "metadata predates them; reinstall the package (pip install -e .)")
            self._points = points
        return self._points

    def names(self) -> list[str]:
        """Every installed name: the built-ins first, then the rest, each sorted (as the metadata lists them)."""
        points = self._entry_points()
        own = [n for n, ep in points.items() if _dist(ep) == "prefdata"]
        return [*own, *sorted(n for n in points if n not in own), *sorted(n for n in self._extra if n not in points)]

    def __getitem__(self, name: str) -> T:
        if name in self._extra:
            return self._extra[name]
        if name not in self._loaded:
            points = self._entry_points()
            if name not in points:
                raise KeyError(name)
            ep = points[name]
            try:
                obj = ep.load()
            except Exception as e:  # whatever importing someone else's package raises
                raise PrefDataError(f"{self.kind} {name!r} ({ep.value}, from {_dist(ep)}) does not load: "
                                    f"{type(e).__name__}: {e}") from None
            if self._check is not None:
                self._check(name, obj)
            self._loaded[name] = obj
        return self._loaded[name]

    def get_or_explain(self, name: str, example: str = "") -> T:
        """The plug-in ``name``, or PrefDataError listing what is installed."""
        if name not in self:
            hint = f" (e.g. {example!r})" if example else ""
            raise PrefDataError(f"unknown {self.kind} {name!r}; installed: {', '.join(self.names())}{hint}")
        return self[name]

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and (name in self._extra or name in self._entry_points())

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self.names())

    def register(self, name: str, obj: T) -> None:
        """Add ``obj`` under ``name`` for this process only (tests, notebooks); an installed name is refused."""
        if name in self:
            raise PrefDataError(f"{self.group}: {name!r} is already installed")
        if self._check is not None:
            self._check(name, obj)
        self._extra[name] = obj

    def load_all(self) -> dict[str, T]:
        """Every installed entry loaded, by entry name (the built-ins first): for a group whose entries
        must all be read to know what they declare (a metric bundle names its metrics inside)."""
        return {name: self[name] for name in self.names()}

    def unregister(self, name: str) -> None:
        """Remove a name ``register`` added."""
        self._extra.pop(name, None)


def _dist(ep: metadata.EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    return dist.metadata["Name"] if dist is not None else "an unknown distribution"
