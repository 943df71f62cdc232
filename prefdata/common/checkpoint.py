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

from prefdata.common.atomic import atomic_path, write_bytes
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
    from safetensors.torch import save

    tensors: dict = {}
    tree = _flatten(state, "", tensors)
    with atomic_path(path, force=True) as tmp:  # serialised in memory, then plain writes: a full disk is one error
        write_bytes(tmp, save(tensors, metadata={META_KEY: json.dumps(tree, sort_keys=True)}), "checkpoint")
    return Path(path)


def check_state_file(path: str | os.PathLike, advice: str = "") -> None:
    """A cheap look at a checkpoint before anything depends on it: a regular file of the folder (no
    link followed), a safetensors header that fits the file, and this project's metadata as JSON.
    The tensors are not read. A PrefDataError naming the file (and ``advice``) when it is damaged."""
    from safetensors import safe_open

    from prefdata.common.paths import open_inside

    tail = f"; {advice}" if advice else ""
    os.close(open_inside(path))
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = (f.metadata() or {}).get(META_KEY)
            keys = set(f.keys())
        tree = json.loads(meta) if meta is not None else None
    except Exception as e:  # safetensors and json raise their own types on damaged files
        raise PrefDataError(f"{path}: damaged checkpoint ({type(e).__name__}: {_one_line(e)}){tail}") from None
    if meta is None:
        raise PrefDataError(f"{path}: not a prefdata checkpoint (no {META_KEY!r} metadata){tail}")
    missing = sorted(_references(tree) - keys)
    if missing:
        raise PrefDataError(f"{path}: damaged checkpoint (the tensor {missing[0]!r} it names is missing){tail}")


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text if len(text) <= 200 else text[:197] + "..."


def _references(tree: Any) -> set[str]:
    """The tensor keys a metadata tree refers to."""
    out: set[str] = set()
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, list):
            stack.extend(node)
        elif isinstance(node, dict):
            if len(node) == 1:
                (tag, value), = node.items()
                if tag in (_TENSOR, _ARRAY, _SCALAR) and isinstance(value, str):
                    out.add(value)
                    continue
            stack.extend(node.values())
    return out


def check_tree(tree: Any, schema: Any, path: str | os.PathLike, where: str = "") -> None:
    """``tree`` (a loaded state) has the shape ``schema`` describes; else a PrefDataError naming the
    file, the entry and what was expected. A schema is a type (``int``, ``float``, ``str``,
    ``dict``, ``list``), a tuple ``(int, low, high)`` for a bounded number, or a dict of the keys
    that must be present, each with its own schema (other keys are allowed)."""
    at = where or "the top"
    if isinstance(schema, dict):
        if not isinstance(tree, dict):
            raise PrefDataError(f"{path}: checkpoint entry {at} is {type(tree).__name__}, expected a mapping")
        for key, sub in schema.items():
            if key not in tree:
                raise PrefDataError(f"{path}: checkpoint has no {f'{where}/' if where else ''}{key} entry")
            check_tree(tree[key], sub, path, f"{where}/{key}" if where else key)
        return
    kind, low, high = schema if isinstance(schema, tuple) else (schema, None, None)
    number = kind in (int, float)
    ok = (isinstance(tree, kind) and not isinstance(tree, bool)) if number else isinstance(tree, kind)
    if kind is float and isinstance(tree, int) and not isinstance(tree, bool):
        ok = True
    if ok and number and ((low is not None and tree < low) or (high is not None and tree > high)
                          or tree != tree):
        raise PrefDataError(f"{path}: checkpoint entry {at} is {tree!r}, expected a number in [{low}, {high}]")
    if not ok:
        raise PrefDataError(f"{path}: checkpoint entry {at} is {type(tree).__name__}, expected {kind.__name__}")


def check_same_shapes(saved: Any, expected: Any, path: str | os.PathLike, where: str = "") -> None:
    """``saved`` (a loaded state) has the keys and the tensor shapes of ``expected`` (the state the
    running code would save, such as a freshly built model's ``state_dict()``); else one line
    naming the file, the entry and both shapes, instead of the multi-line error of
    ``load_state_dict``."""
    import torch

    at = where or "the top"
    if isinstance(expected, (torch.Tensor, np.ndarray)):
        shape = tuple(getattr(saved, "shape", ()) or ()) if isinstance(saved, (torch.Tensor, np.ndarray)) else None
        if shape is None:
            raise PrefDataError(f"{path}: checkpoint entry {at} is {type(saved).__name__}, expected a tensor")
        if shape != tuple(expected.shape):
            raise PrefDataError(f"{path}: checkpoint entry {at} has shape {list(shape)}, this run needs "
                                f"{list(expected.shape)}")
        return
    if isinstance(expected, dict):
        if not isinstance(saved, dict):
            raise PrefDataError(f"{path}: checkpoint entry {at} is {type(saved).__name__}, expected a mapping")
        missing = [k for k in expected if k not in saved]
        extra = [k for k in saved if k not in expected]
        if missing or extra:
            name = (missing or extra)[0]
            raise PrefDataError(f"{path}: checkpoint {'lacks' if missing else 'has an unexpected'} entry "
                                f"{f'{where}/' if where else ''}{name} (a state of another model?)")
        for k, v in expected.items():
            check_same_shapes(saved[k], v, path, f"{where}/{k}" if where else str(k))
        return
    if isinstance(expected, (list, tuple)):
        if not isinstance(saved, (list, tuple)) or len(saved) != len(expected):
            raise PrefDataError(f"{path}: checkpoint entry {at} does not match this run's ({len(expected)} items)")
        for k, (a, b) in enumerate(zip(saved, expected)):
            check_same_shapes(a, b, path, f"{where}/{k}")


def load_state(path: str | os.PathLike) -> Any:
    """The state ``save_state`` wrote; a PrefDataError naming the file when it is damaged or foreign."""
    from safetensors import safe_open
    from safetensors.torch import load_file

    from prefdata.common.paths import open_inside

    os.close(open_inside(path))  # a link or a FIFO in a run folder is refused, not followed
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = (f.metadata() or {}).get(META_KEY)
        if meta is None:
            raise PrefDataError(f"{path}: not a prefdata checkpoint (no {META_KEY!r} metadata)")
        return _unflatten(json.loads(meta), load_file(str(path)))
    except PrefDataError:
        raise
    except Exception as e:  # safetensors and json raise their own types on damaged files
        raise PrefDataError(f"{path}: unreadable checkpoint ({type(e).__name__}: {_one_line(e)})") from None
