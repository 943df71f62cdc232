"""A restricted unpickler for pickles made by other projects.

``pickle.load`` runs whatever callable a file names, so a label file from a stranger can execute
code. ``safe_load`` resolves only the globals listed here: numpy's array and scalar reconstruction
(under both the numpy 1 ``numpy.core`` and numpy 2 ``numpy._core`` module names) and the few
harmless containers the formats use. Classes of the ``imitation`` library are mapped to local
stand-ins that only hold attributes, so imitation is never imported. Anything else is refused
before it is called.
"""

from __future__ import annotations

import codecs
import collections
import io
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np
from numpy._core.multiarray import _reconstruct, scalar

from prefdata.common.errors import PrefDataError


class Fragment:
    """Stand-in for imitation's ``Trajectory`` / ``TrajectoryWithRew``: ``obs`` (T + 1, ...),
    ``acts`` (T, ...), ``infos``, ``terminal``, and ``rews`` (T,) where the original had them."""

    def __setstate__(self, state: Any) -> None:
        _set_attributes(self, state)


class PickledPreferenceDataset:
    """Stand-in for imitation's ``PreferenceDataset``: ``fragments1``, ``fragments2`` (lists of
    fragments), ``preferences`` (N,) float, P(FIRST fragment preferred), ``max_size``."""

    def __setstate__(self, state: Any) -> None:
        _set_attributes(self, state)


def _set_attributes(obj: object, state: Any) -> None:
    # Frozen dataclasses pickle their fields as a dict, or as (dict, slot dict); only plain names are kept.
    if isinstance(state, tuple) and len(state) == 2:
        merged: dict = {}
        for part in state:
            if isinstance(part, dict):
                merged.update(part)
        state = merged
    if not isinstance(state, dict):
        raise pickle.UnpicklingError(f"unexpected state of type {type(state).__name__} for {type(obj).__name__}")
    for key, value in state.items():
        if not isinstance(key, str) or not key.isidentifier():
            raise pickle.UnpicklingError(f"unexpected attribute name {key!r}")
        object.__setattr__(obj, key, value)


def _latin1_bytes(text: str, encoding: str = "latin1") -> bytes:
    """Protocol 2 pickles store bytes as ``_codecs.encode(str, "latin1")``; only that use is allowed."""
    if not isinstance(text, str) or encoding not in ("latin1", "latin-1"):
        raise pickle.UnpicklingError(f"_codecs.encode is only allowed for latin1 text, got {encoding!r}")
    return codecs.encode(text, "latin1")


_NUMPY_CORE = ("numpy.core.multiarray", "numpy._core.multiarray")
_ALLOWED: dict[tuple[str, str], Any] = {
    **{(m, "_reconstruct"): _reconstruct for m in _NUMPY_CORE},
    **{(m, "scalar"): scalar for m in _NUMPY_CORE},
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("collections", "OrderedDict"): collections.OrderedDict,
    ("_codecs", "encode"): _latin1_bytes,
    ("imitation.data.types", "Trajectory"): Fragment,
    ("imitation.data.types", "TrajectoryWithRew"): Fragment,
    ("imitation.algorithms.preference_comparisons", "PreferenceDataset"): PickledPreferenceDataset,
}
# Scalar types themselves, as pickled where a file stores e.g. dtype=np.float64 as a value.
for _name in ("float64", "float32", "int64", "int32", "bool_"):
    _ALLOWED[("numpy", _name)] = getattr(np, _name)


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        try:
            return _ALLOWED[(module, name)]
        except KeyError:
            raise pickle.UnpicklingError(f"the file asks for {module}.{name}, which is not allowed") from None

    def persistent_load(self, pid: Any) -> Any:
        raise pickle.UnpicklingError("persistent references are not allowed")


def safe_loads(data: bytes, what: str = "pickle") -> Any:
    """Unpickle ``data`` allowing only the globals above. ``what`` names the source in errors."""
    try:
        return _RestrictedUnpickler(io.BytesIO(data)).load()
    except pickle.UnpicklingError as e:
        raise PrefDataError(f"{what}: refused to unpickle ({e}); only numpy arrays, builtin containers "
                            "and imitation's trajectory and preference classes are read") from None
    except (EOFError, ValueError, TypeError, AttributeError, IndexError, KeyError, MemoryError, OverflowError,
            UnicodeDecodeError, RecursionError) as e:
        raise PrefDataError(f"{what}: not a readable pickle ({type(e).__name__}: {e})") from None


def safe_load(path: str | os.PathLike) -> Any:
    """Unpickle a file with the restricted unpickler. Missing files raise PrefDataError."""
    path = Path(path)
    if not path.is_file():
        raise PrefDataError(f"{path}: no such file")
    return safe_loads(path.read_bytes(), str(path))
