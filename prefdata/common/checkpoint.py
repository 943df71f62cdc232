"""Pickle-free state files: a nested state (dicts, lists, tuples, numbers, strings, torch tensors,
numpy arrays and scalars) in one safetensors file.

Every tensor and array is a safetensors tensor; the rest of the tree (counters, lists, the numpy
generators' states as plain integers, optimiser hyperparameters) is JSON in the file's metadata, with
each tensor replaced by a reference to its key. Loading runs no code from the file: safetensors reads
raw buffers and JSON reads data, so a checkpoint handed over by anyone is safe to open, unlike
a pickled torch checkpoint. One file, replaced atomically, so tensors and counters always match.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from prefdata.common.atomic import atomic_path
from prefdata.common.errors import PrefDataError

META_KEY = "prefdata.state"
_TENSOR, _ARRAY, _SCALAR, _TUPLE, _ITEMS = "__tensor__", "__array__", "__npscalar__", "__tuple__", "__items__"


def _flatten(obj: Any, path: str, tensors: dict) -> Any:
    """``obj`` as JSON data, its tensors and arrays moved into ``tensors`` under their tree path."""
    import torch

    if isinstance(obj, (torch.Tensor, np.ndarray, np.generic)):
        key = path or "."
        while key in tensors:  # two tree paths that print alike (a key holding "/")
            key += "'"
        if isinstance(obj, torch.Tensor):
            tensors[key] = obj.detach().to("cpu").contiguous().clone()
            return {_TENSOR: key}
        tensors[key] = torch.from_numpy(np.array(obj, order="C"))  # a copy; keeps 0-d as 0-d
        return {_ARRAY if isinstance(obj, np.ndarray) else _SCALAR: key}
    if isinstance(obj, dict):
        if all(isinstance(k, str) for k in obj):
            return {k: _flatten(v, f"{path}/{k}", tensors) for k, v in obj.items()}
        return {_ITEMS: [[k, _flatten(v, f"{path}/{k}", tensors)] for k, v in obj.items()]}
    if isinstance(obj, tuple):
        return {_TUPLE: [_flatten(v, f"{path}/{i}", tensors) for i, v in enumerate(obj)]}
    if isinstance(obj, list):
        return [_flatten(v, f"{path}/{i}", tensors) for i, v in enumerate(obj)]
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise TypeError(f"a checkpoint cannot hold {type(obj).__name__} (at {path or 'the top'})")


def _unflatten(obj: Any, tensors: dict) -> Any:
    if isinstance(obj, list):
        return [_unflatten(v, tensors) for v in obj]
    if not isinstance(obj, dict):
        return obj
    if len(obj) == 1:
        (tag, value), = obj.items()
        if tag == _TENSOR:
            return tensors[value]
        if tag == _ARRAY:
            return tensors[value].numpy()
        if tag == _SCALAR:
            return tensors[value].numpy()[()]
        if tag == _TUPLE:
            return tuple(_unflatten(v, tensors) for v in value)
        if tag == _ITEMS:
            return {k: _unflatten(v, tensors) for k, v in value}
    return {k: _unflatten(v, tensors) for k, v in obj.items()}


def save_state(path: str | os.PathLike, state: Any) -> Path:
    """Write ``state`` to ``path`` (a .safetensors file), atomically."""
    from safetensors.torch import save_file

    tensors: dict = {}
    tree = _flatten(state, "", tensors)
    with atomic_path(path, force=True) as tmp:
        save_file(tensors, str(tmp), metadata={META_KEY: json.dumps(tree, sort_keys=True)})
    return Path(path)


def load_state(path: str | os.PathLike) -> Any:
    """The state ``save_state`` wrote; a PrefDataError naming the file when it is damaged or foreign."""
    from safetensors import safe_open
    from safetensors.torch import load_file

    try:
        with safe_open(str(path), framework="pt") as f:
            meta = (f.metadata() or {}).get(META_KEY)
        if meta is None:
            raise PrefDataError(f"{path}: not a prefdata checkpoint (no {META_KEY!r} metadata)")
        return _unflatten(json.loads(meta), load_file(str(path)))
    except PrefDataError:
        raise
    except Exception as e:  # safetensors and json raise their own types on damaged files
        raise PrefDataError(f"{path}: unreadable checkpoint ({type(e).__name__}: {e})") from None
