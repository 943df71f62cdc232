"""A restricted unpickler for pickles made by other projects.

``pickle.load`` runs whatever callable a file names, so a label file from a stranger can execute
code. ``safe_load`` resolves only the globals listed here: numpy's array and scalar reconstruction
(under both the numpy 1 ``numpy.core`` and numpy 2 ``numpy._core`` module names) and the few
harmless containers the formats use. Classes of the ``imitation`` library are mapped to local
stand-ins that only hold attributes, so imitation is never imported. Anything else is refused
before it is called.

numpy's own reconstruction is not handed a file's bytes either: ``dtype.__setstate__`` and
``ndarray.__setstate__`` trust their argument (a fuzzed pickle made them raise SystemError and
crash the process with a segmentation fault). Dtypes, arrays and scalars are unpickled into
stand-ins that only record what the file says; after loading, each is checked (a plain dtype
without fields, a shape whose size matches the bytes) and then built with ``np.frombuffer``.
"""

from __future__ import annotations

import codecs
import collections
import io
import os
import pickle
import pickletools
from pathlib import Path
from typing import Any

import numpy as np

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


class _DtypeState:
    """What a pickle says of a dtype: the spec ``np.dtype`` was called with and the state it set."""

    def __init__(self, spec: Any = None, align: Any = False, copy: Any = True):
        self.spec, self.state = spec, None

    def __setstate__(self, state: Any) -> None:
        self.state = state

    def build(self) -> np.dtype:
        """The dtype, for a plain (non-structured, non-subarray) spec only."""
        if not isinstance(self.spec, str) or len(self.spec) > 16:
            raise pickle.UnpicklingError(f"unexpected dtype spec {self.spec!r}")
        try:
            dt = np.dtype(self.spec)
        except (TypeError, ValueError) as e:
            raise pickle.UnpicklingError(f"unexpected dtype spec {self.spec!r} ({e})") from None
        if dt.kind not in "biufcOUS" or dt.fields is not None or dt.subdtype is not None:
            raise pickle.UnpicklingError(f"unsupported dtype {self.spec!r}")
        state = self.state
        if state is not None:
            if not (isinstance(state, tuple) and len(state) in (8, 9) and state[1] in ("<", ">", "|", "=")
                    and state[2] is None and state[3] is None and state[4] is None):
                raise pickle.UnpicklingError(f"unexpected state of dtype {self.spec!r}")
            if state[1] in "<>" and dt.byteorder != "|":
                dt = dt.newbyteorder(state[1])
        return dt


class _ArrayState:
    """What a pickle says of an ndarray (``_reconstruct`` then its state), built once checked."""

    def __init__(self, *args: Any):
        self.state = None

    def __setstate__(self, state: Any) -> None:
        self.state = state

    def build(self) -> np.ndarray:
        st = self.state
        if not (isinstance(st, tuple) and len(st) == 5 and st[0] == 1 and isinstance(st[1], tuple)
                and isinstance(st[3], bool)):
            raise pickle.UnpicklingError("unexpected state of a numpy array")
        _, shape, dtype, fortran, raw = st
        if not all(isinstance(n, int) and n >= 0 for n in shape) or len(shape) > 32:
            raise pickle.UnpicklingError(f"unexpected shape {shape!r} of a numpy array")
        dt = _materialise(dtype)
        if not isinstance(dt, np.dtype):
            raise pickle.UnpicklingError("a numpy array without a dtype")
        size = int(np.prod(shape, dtype=object))
        order = "F" if fortran else "C"
        if dt.kind == "O":
            if not isinstance(raw, list) or len(raw) != size:
                raise pickle.UnpicklingError(f"an object array of shape {shape} holds {type(raw).__name__} data")
            out = np.empty(size, dtype=object)
            out[:] = [_materialise(v) for v in raw] if size else []
            return out.reshape(shape, order=order)
        if not isinstance(raw, (bytes, bytearray)) or len(raw) != size * dt.itemsize:
            raise pickle.UnpicklingError(f"a {dt} array of shape {shape} needs {size * dt.itemsize} bytes, "
                                         f"the file has {len(raw) if isinstance(raw, (bytes, bytearray)) else raw!r}")
        return np.frombuffer(bytes(raw), dtype=dt).reshape(shape, order=order).copy()


class _ScalarState:
    """A numpy scalar: its dtype and bytes (or the object of an object scalar)."""

    def __init__(self, dtype: Any = None, raw: Any = None):
        self.dtype, self.raw = dtype, raw

    def build(self) -> Any:
        dt = _materialise(self.dtype)
        if not isinstance(dt, np.dtype):
            raise pickle.UnpicklingError("a numpy scalar without a dtype")
        if dt.kind == "O":
            return _materialise(self.raw)
        if not isinstance(self.raw, (bytes, bytearray)) or len(self.raw) != dt.itemsize:
            raise pickle.UnpicklingError(f"a {dt} scalar needs {dt.itemsize} bytes")
        return np.frombuffer(bytes(self.raw), dtype=dt)[0]


def _materialise(obj: Any, depth: int = 0) -> Any:
    """The loaded object with every stand-in of numpy's built and checked."""
    if depth > 200:
        raise pickle.UnpicklingError("nested too deeply")
    if isinstance(obj, (_DtypeState, _ArrayState, _ScalarState)):
        return obj.build()
    if isinstance(obj, list):
        return [_materialise(v, depth + 1) for v in obj]
    if isinstance(obj, tuple):
        return tuple(_materialise(v, depth + 1) for v in obj)
    if isinstance(obj, dict):
        out = type(obj)() if isinstance(obj, collections.OrderedDict) else {}
        for k, v in obj.items():
            out[_materialise(k, depth + 1)] = _materialise(v, depth + 1)
        return out
    if isinstance(obj, (Fragment, PickledPreferenceDataset)):
        for k, v in list(vars(obj).items()):
            object.__setattr__(obj, k, _materialise(v, depth + 1))
    return obj


def _latin1_bytes(text: str, encoding: str = "latin1") -> bytes:
    """Protocol 2 pickles store bytes as ``_codecs.encode(str, "latin1")``; only that use is allowed."""
    if not isinstance(text, str) or encoding not in ("latin1", "latin-1"):
        raise pickle.UnpicklingError(f"_codecs.encode is only allowed for latin1 text, got {encoding!r}")
    return codecs.encode(text, "latin1")


_NUMPY_CORE = ("numpy.core.multiarray", "numpy._core.multiarray")
_ALLOWED: dict[tuple[str, str], Any] = {
    **{(m, "_reconstruct"): _ArrayState for m in _NUMPY_CORE},
    **{(m, "scalar"): _ScalarState for m in _NUMPY_CORE},
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): _DtypeState,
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
        # Every opcode parsed first (pure Python, reading only the bytes there are): the C unpickler
        # allocates what a length field says before it finds the data missing (a fuzzed length gave
        # a MemoryError, and once a SystemError), so it only ever meets lengths the data has.
        for _ in pickletools.genops(data):
            pass
        return _materialise(_RestrictedUnpickler(io.BytesIO(data)).load())
    except pickle.UnpicklingError as e:
        raise PrefDataError(f"{what}: refused to unpickle ({e}); only numpy arrays, builtin containers "
                            "and imitation's trajectory and preference classes are read") from None
    except (EOFError, ValueError, TypeError, AttributeError, IndexError, KeyError, MemoryError, OverflowError,
            UnicodeDecodeError, RecursionError, SystemError) as e:
        raise PrefDataError(f"{what}: not a readable pickle ({type(e).__name__}: {e})") from None


def safe_load(path: str | os.PathLike) -> Any:
    """Unpickle a file with the restricted unpickler. Missing files raise PrefDataError."""
    path = Path(path)
    if not path.is_file():
        raise PrefDataError(f"{path}: no such file")
    return safe_loads(path.read_bytes(), str(path))
