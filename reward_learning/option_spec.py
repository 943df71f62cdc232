"""Option strings of the form ``key=value,key=value`` (``--mixup``, ``--surf``)."""

from __future__ import annotations

from prefdata.common.errors import PrefDataError


def key_values(spec: str, what: str) -> list[tuple[str, str]]:
    """Split ``spec`` (already lower-cased) into (key, value) pairs, refusing items without a value
    and keys given twice; ``what`` names the option in the error."""
    seen: set[str] = set()
    out = []
    for item in spec.split(","):
        key, sep, value = (s.strip() for s in item.partition("="))
        if not sep or not value:
            raise PrefDataError(f"{what}: expected key=value in {spec!r}, got {item!r}")
        if key in seen:
            raise PrefDataError(f"{what}: {key!r} given twice in {spec!r}")
        seen.add(key)
        out.append((key, value))
    return out
