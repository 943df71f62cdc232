"""Validated readers of the files the toolkit writes and reads back: a run folder's ``config.json``
and ``summary.json``, results logs (JSON lines). Such a file may have been edited, damaged or
handed over by someone else, so it is checked like any user input before it is used: one
PrefDataError naming the file, the field and what was expected, never a KeyError or a huge
allocation later on.

The checks are written against a small schema language (``check``) instead of one hand-written
test per field:

- a type (``int``, ``float``, ``str``, ``bool``, ``dict``, ``list``): the value has it (``float``
  takes integers too; numbers never take booleans; NaN and infinities are refused);
- ``Num(kind, low, high, finite)``: a number in [low, high] (with ``finite=False`` NaN and
  infinities too: a metric that could not be computed);
- ``Opt(schema)``: the value may also be null or absent;
- ``{key: schema}``: an object holding each key (other keys are allowed);
- ``Each(schema)``: a list (or, with ``values=True``, an object) whose every item has ``schema``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prefdata.common.errors import PrefDataError
from prefdata.common.memory import check_memory
from prefdata.common.paths import check_regular_file, read_inside

JSON_LIMIT = 64 << 20
"""The largest JSON file of a run folder read back (config.json, summary.json): 64 MB."""
LOG_LIMIT = 1 << 30
"""The largest results log read back: 1 GB."""


@dataclass(frozen=True)
class Num:
    kind: type = int
    low: float | None = None
    high: float | None = None
    finite: bool = True


@dataclass(frozen=True)
class Opt:
    schema: Any


@dataclass(frozen=True)
class Each:
    schema: Any
    values: bool = False


_NAMES = {int: "a whole number", float: "a number", str: "a string", bool: "true or false", dict: "an object",
          list: "a list"}


def _shown(value: Any) -> str:
    text = json.dumps(value) if isinstance(value, (dict, list, str, int, float, bool)) or value is None else repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _number(value: Any, kind: type) -> bool:
    if isinstance(value, bool):
        return False
    return isinstance(value, int) if kind is int else isinstance(value, (int, float))


def check(value: Any, schema: Any, file: str | os.PathLike, field: str = "") -> None:  # noqa: C901 (one branch per kind of schema entry, recursive)
    """``value`` has the shape ``schema`` describes; else one PrefDataError naming ``file``, the
    field (a dotted path) and what was expected."""
    at = field or "the top level"
    if isinstance(schema, Opt):
        if value is not None:
            check(value, schema.schema, file, field)
        return
    if isinstance(schema, dict):
        if not isinstance(value, dict):
            raise PrefDataError(f"{file}: {at} is {_shown(value)}, expected an object")
        for key, sub in schema.items():
            inner = f"{field}.{key}" if field else key
            if key not in value:
                if isinstance(sub, Opt):
                    continue
                raise PrefDataError(f"{file}: no field {inner}")
            check(value[key], sub, file, inner)
        return
    if isinstance(schema, Each):
        container = dict if schema.values else list
        if not isinstance(value, container):
            raise PrefDataError(f"{file}: {at} is {_shown(value)}, expected {_NAMES[container]}")
        items = value.items() if isinstance(value, dict) else enumerate(value)
        for key, item in items:
            check(item, schema.schema, file, f"{field}.{key}" if field else str(key))
        return
    num = schema if isinstance(schema, Num) else Num(schema) if schema in (int, float) else None
    if num is not None:
        if not _number(value, num.kind):
            raise PrefDataError(f"{file}: {at} is {_shown(value)}, expected {_NAMES[num.kind]}")
        if isinstance(value, float) and not math.isfinite(value):
            if not num.finite:
                return
            raise PrefDataError(f"{file}: {at} is {value}, expected a finite number")
        if (num.low is not None and value < num.low) or (num.high is not None and value > num.high):
            bounds = (f"at least {num.low}" if num.high is None else f"at most {num.high}" if num.low is None
                      else f"in [{num.low}, {num.high}]")
            raise PrefDataError(f"{file}: {at} is {_shown(value)}, expected {_NAMES[num.kind]} {bounds}")
        return
    if not isinstance(value, schema) or (schema is not bool and isinstance(value, bool)):
        raise PrefDataError(f"{file}: {at} is {_shown(value)}, expected {_NAMES.get(schema, schema.__name__)}")


def read_json_inside(path: str | os.PathLike, schema: Any = dict, limit: int = JSON_LIMIT) -> Any:
    """A JSON file of a folder the project made (no link followed, no FIFO waited on), checked
    against ``schema``."""
    try:
        value = json.loads(read_inside(path, limit=limit))
    except FileNotFoundError:
        raise PrefDataError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise PrefDataError(f"{path}: unreadable ({e})") from None
    except json.JSONDecodeError as e:
        raise PrefDataError(f"{path}: not JSON ({e.msg} at line {e.lineno})") from None
    check(value, schema, path)
    return value


def read_json_lines(path: str | os.PathLike, schema: Any = dict, limit: int = LOG_LIMIT,
                    what: str = "results log") -> list[Any]:
    """A JSON-lines file (a results log): a regular file (possibly reached through a link: the user
    names it), every non-empty line one JSON value of ``schema``; an error names the file and line."""
    path = Path(path)
    if not os.path.lexists(path):
        raise PrefDataError(f"{path}: no such {what}")
    check_regular_file(path, what)
    size = path.stat().st_size
    if size > limit:
        raise PrefDataError(f"{what} {path} holds {size} bytes, more than the {limit} a log is read with")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise PrefDataError(f"{what} {path}: unreadable ({e})") from None
    out = []
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            value = json.loads(line)
        except json.JSONDecodeError as e:
            raise PrefDataError(f"{path}:{n}: not a JSON line ({e.msg}); a {what} holds one JSON object a line") from None
        check(value, schema, f"{path}:{n}")
        out.append(value)
    return out


# ----------------------------------------------------------------------- reward-train run folders

LAYER_LIMIT = 1 << 16
"""The widest layer, the most layers and members a reward run's config.json may name."""

REWARD_CONFIG = {
    "config": dict,
    "mixup": {"spec": str},
    "model": {"in_dim": Num(int, 1, 1 << 20), "hidden": Num(int, 1, LAYER_LIMIT), "layers": Num(int, 1, 64),
              "members": Num(int, 1, 1024)},
    "dataset": {"obs_dim": Num(int, 1, 1 << 20), "act_dim": Num(int, 1, 1 << 20)},
}
REWARD_SUMMARY = {"done": bool, "epochs": Opt(Num(int, 0)), "steps": Opt(Num(int, 0))}


def parameter_bytes(in_dim: int, hidden: int, layers: int, members: int) -> int:
    """float32 bytes of a reward ensemble of this size (weights and biases of every member)."""
    per_member = in_dim * hidden + (layers - 1) * hidden * hidden + hidden + layers * hidden + 1
    return 4 * members * per_member


def read_reward_run(run_dir: str | os.PathLike, files: Iterable[str] = ("config.json", "summary.json",
                                                                         "weights.safetensors", "snapshots")
                    ) -> tuple[dict, dict]:
    """``config.json`` and ``summary.json`` of a finished reward-train run, validated: no link or
    special file among the run's files, the model's sizes positive integers that fit in memory and
    agree with the dataset's dims, a mixup spec, a summary with ``done``."""
    from prefdata.common.runfolder import RunFolder

    run_dir = Path(run_dir)
    RunFolder(run_dir, "reward-train", files).check_no_links()
    info = read_json_inside(run_dir / "config.json", REWARD_CONFIG)
    summary = read_json_inside(run_dir / "summary.json", REWARD_SUMMARY)
    m, d = info["model"], info["dataset"]
    if m["in_dim"] != d["obs_dim"] + d["act_dim"]:
        raise PrefDataError(f"{run_dir / 'config.json'}: model.in_dim is {m['in_dim']}, expected dataset.obs_dim + "
                            f"dataset.act_dim = {d['obs_dim'] + d['act_dim']}")
    check_memory(parameter_bytes(m["in_dim"], m["hidden"], m["layers"], m["members"]),
                 f"the reward model of {run_dir / 'config.json'}", "the file's model sizes are not those of a run "
                 "this machine trained")
    sizes = [m["in_dim"]] + [m["hidden"]] * m["layers"] + [1]
    expected = {**{f"weights.{i}": (m["members"], a, b) for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:]))},
                **{f"biases.{i}": (m["members"], 1, b) for i, b in enumerate(sizes[1:])}}
    weights = [run_dir / "weights.safetensors"]
    if (run_dir / "snapshots").is_dir():
        weights += sorted((run_dir / "snapshots").glob("epoch-*.safetensors"))
    for path in weights:
        if path.exists():
            check_tensor_shapes(path, expected, f"the model of {run_dir / 'config.json'}")
    return info, summary


def check_tensor_shapes(path: str | os.PathLike, expected: Mapping[str, tuple[int, ...]], against: str) -> None:
    """A safetensors file holds exactly the tensors ``expected`` names, of those shapes (only the
    header is read); else one line naming the file, the first tensor that differs and both shapes."""
    from safetensors import safe_open

    try:
        with safe_open(str(path), framework="numpy") as f:  # the header only; "pt" would import PyTorch
            shapes = {k: tuple(f.get_slice(k).get_shape()) for k in f.keys()}
    except Exception as e:  # safetensors raises its own types on damaged files
        raise PrefDataError(f"{path}: unreadable weights ({type(e).__name__}: {' '.join(str(e).split())[:160]})") from None
    missing = sorted(set(expected) - set(shapes))
    extra = sorted(set(shapes) - set(expected))
    if missing or extra:
        name = (missing or extra)[0]
        raise PrefDataError(f"{path}: {'no tensor' if missing else 'an unexpected tensor'} {name!r} for {against} "
                            f"({len(shapes)} tensors, expected {len(expected)})")
    for name, shape in expected.items():
        if shapes[name] != tuple(shape):
            raise PrefDataError(f"{path}: tensor {name!r} has shape {list(shapes[name])}, {against} needs {list(shape)}")
