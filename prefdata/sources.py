"""Where episodes come from: ``resolve(spec)`` turns an --env / --source string into a source.

A source has ``name``, ``env_id``, ``domain``, ``obs_dim``, ``act_dim``, ``episode_length``,
``obs_keys``, ``default_segment_length``, ``describe() -> dict`` and
``episodes(n, seed, split, progress) -> EpisodeSet``.
"""

from __future__ import annotations

from typing import Protocol

from prefdata.common.errors import PrefDataError
from prefdata.episodes import EpisodeSet


class EpisodeSource(Protocol):
    name: str
    domain: str
    obs_dim: int
    act_dim: int
    episode_length: int
    default_segment_length: int

    @property
    def env_id(self) -> str: ...

    @property
    def obs_keys(self) -> list[str]: ...

    def describe(self) -> dict: ...

    def episodes(self, n: int, seed: int, split: str = "pool", progress: bool = False) -> EpisodeSet: ...


def known_envs() -> list[str]:
    """Names accepted by ``--env`` (the nine tasks' full ids are accepted too)."""
    from prefdata.envs import env_names

    return ["synthetic", *env_names()]


def is_simulator(spec: str) -> bool:
    """Whether ``spec`` names a simulator env (whose rollouts record physics, so they can be rendered)."""
    from prefdata.envs import ENVS

    return any(spec in (e.name, e.env_id) for e in ENVS.values())


def resolve(spec: str, **options) -> EpisodeSource:
    """An episode source for an env name (``synthetic``, ``walker``, ...) or ``KIND:ARG``."""
    if spec == "synthetic":
        from prefdata.synthetic import SyntheticSource

        return SyntheticSource(**options)
    if is_simulator(spec):
        from prefdata.rollouts import SimulatorSource

        return SimulatorSource(spec, **options)
    kind, sep, location = spec.partition(":")
    if sep and kind in ("minari", "d4rl"):
        from prefdata.importers.offline_source import OfflineSource

        return OfflineSource(kind, location, **options)
    raise PrefDataError(f"unknown env {spec!r}; known envs: {', '.join(known_envs())}")
