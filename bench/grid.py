"""A sweep's grid: GRID.toml read into datasets, axes and fixed settings, expanded into cells.

A cell is one point of the product of the axes (datasets x every list in ``[grid]``); its identity is
a hash of everything that determines its result (the dataset's content key, the cell function, and
the cell function's resolved config), so an unchanged cell keeps its folder across runs and edits
of the grid.
"""

from __future__ import annotations

import hashlib
import importlib
import itertools
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any, Protocol

import tomllib

from prefdata.common.errors import PrefDataError
from prefdata.common.paths import check_regular_file
from prefdata.teachers import parse_teacher

DEFAULT_CELL = "bench.cells.default"
MOVED_CELLS = {"eval.sweep.cell": DEFAULT_CELL, "eval.sweep.robustness": "bench.cells.robustness",
               "eval.sweep.online": "bench.cells.online"}
"""The built-in cell modules by the names they had before grids moved out of ``eval``."""
_KEY_NAMES = {new: old for old, new in MOVED_CELLS.items()}
DATA_AXES = ("teacher", "data_seed")
"""Axes that change the dataset, not the cell function's config."""
_RECIPE_KEYS = {"name", "env", "env_options", "n", "segment_length", "episodes", "heldout"}
_FILE_KEYS = {"name", "path"}
_SWEEP_KEYS = {"name", "out", "cache", "cell"}


class CellFunction(Protocol):
    """What ``[sweep] cell = "MODULE"`` names: a module with these two functions."""

    def resolve(self, params: dict) -> dict:
        """Validate ``params`` (``[train]`` plus the cell's axis values) and return the full config,
        defaults filled in, JSON-serialisable. Raises PrefDataError naming a bad key or value."""

    def run(self, dataset: Path, config: dict, workdir: Path) -> dict:
        """Do the cell's work on ``dataset`` with the resolved ``config`` in ``workdir`` (kept across
        attempts, so a killed cell may resume) and return its metrics: a flat dict of numbers.

        A ``run`` that also takes a ``shared`` keyword gets the sweep's ``OUT/shared`` folder, for work
        that several cells would otherwise repeat: what it keeps there must be a pure function of a key
        it computes from its inputs, and it must lock what cells in other workers may build at once."""


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def content_key(obj: Any) -> str:
    """sha256 of the canonical JSON of ``obj``."""
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()


def safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.=+-]+", "_", text).strip("_")[:80] or "cell"


@dataclass(frozen=True)
class PoolRecipe:
    """A segment pool to generate once: episodes from ``env``, ``n`` queries cut from them, labelled
    by the oracle. Teachers are applied afterwards by relabelling, so all of them share its segments."""

    env: str
    n: int
    seed: int
    segment_length: int | None = None
    """None: the env's default (50 DMControl, 25 Meta-world and synthetic)."""
    episodes: int | None = None
    """Pool episodes; None: the env's default (about 100k steps; 20 synthetic)."""
    heldout: int = 100
    env_options: tuple[tuple[str, Any], ...] = ()
    source_key: str = ""
    """Content key of the episode source's ``describe()`` (its behaviours: policy snapshots, noise), so
    that a retrained policy zoo gives new pools rather than reusing the cached ones."""

    def to_dict(self) -> dict:
        return {"env": self.env, "env_options": dict(self.env_options), "n": self.n, "seed": self.seed,
                "segment_length": self.segment_length, "episodes": self.episodes, "heldout": self.heldout,
                "source_key": self.source_key}

    @property
    def key(self) -> str:
        return content_key({"pool": self.to_dict()})


@dataclass(frozen=True)
class DatasetSpec:
    """The dataset a cell trains on: a generated pool or an existing file, relabelled by ``teacher``
    with ``seed`` (``teacher`` None: the file's own labels)."""

    name: str
    pool: PoolRecipe | None = None
    path: str | None = None
    path_hash: str | None = None
    teacher: str | None = None
    seed: int = 0

    @property
    def key(self) -> str:
        base = {"pool": self.pool.key} if self.pool else {"file": self.path_hash}
        teacher = parse_teacher(self.teacher).to_dict() if self.teacher is not None else None
        return content_key({"dataset": base, "teacher": teacher, "seed": self.seed if teacher else None})

    def to_dict(self) -> dict:
        return {"name": self.name, "pool": self.pool.to_dict() if self.pool else None, "path": self.path,
                "teacher": self.teacher, "seed": self.seed, "key": self.key}


@dataclass(frozen=True)
class Cell:
    """One run of the sweep."""

    index: int
    """Position in the grid's order (tables follow it)."""
    axes: dict
    """The value of every axis for this cell: dataset, teacher, data_seed and the ``[grid]`` lists."""
    dataset: DatasetSpec
    config: dict
    """The cell function's resolved config."""
    key: str
    """sha256 of (cell function, dataset key, config): the cell's identity."""

    @property
    def label(self) -> str:
        return safe_name("-".join(f"{v}" if k in ("dataset", "teacher", "mixup") else f"{k}={v}"
                                  for k, v in self.axes.items()))

    @property
    def dirname(self) -> str:
        return f"{self.label}-{self.key[:12]}"


@dataclass
class Grid:
    """A parsed GRID.toml."""

    name: str
    out: Path
    """The sweep's folder: cells/, results.jsonl, table.md, table.json, plots."""
    cache: Path
    """Where generated datasets are kept, named by content key (shared by every cell that uses one)."""
    cell_module: str
    datasets: list[dict]
    axes: dict[str, list]
    """``[grid]``: name -> list of values, in file order; their product (with datasets) is the cells."""
    fixed: dict
    """``[train]`` (and ``[eval]`` as key "eval"): settings shared by every cell."""
    source: Path | None = None
    cells: list[Cell] = field(default_factory=list)

    def cell_function(self) -> ModuleType:
        return load_cell_module(self.cell_module)


def cell_key_name(module: str) -> str:
    """The name a cell module puts into its cells' keys: a built-in cell keeps the name it had when
    the committed results logs were written, so that moving the module changes no cell's key (and
    no finished cell reruns)."""
    return _KEY_NAMES.get(module, module)


def load_cell_module(name: str) -> ModuleType:
    if name in MOVED_CELLS:
        raise PrefDataError(f"grid: the cell module {name!r} is now {MOVED_CELLS[name]!r}; "
                            "change [sweep] cell (finished cells keep their keys)")
    try:
        module = importlib.import_module(name)
    except ImportError as e:
        raise PrefDataError(f"grid: cannot import the cell module {name!r}: {e}") from None
    for fn in ("resolve", "run"):
        if not callable(getattr(module, fn, None)):
            raise PrefDataError(f"grid: the cell module {name!r} has no function {fn}()")
    return module


def _check_keys(where: str, table: dict, allowed: set[str]) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise PrefDataError(f"grid: unknown key(s) {', '.join(unknown)} in {where}; allowed: {', '.join(sorted(allowed))}")


def _int(where: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise PrefDataError(f"grid: {where} must be a whole number >= {minimum}, got {value!r}")
    return value


GRID_LIMIT = 16 << 20
"""The largest grid file read (a grid is a few kilobytes of TOML)."""


def read_grid(path: str | os.PathLike, out: str | os.PathLike | None = None) -> Grid:
    """Parse GRID.toml and expand its cells. Relative paths in the file are taken from the current
    folder, as on the command line. ``out`` overrides ``[sweep] out``."""
    path = Path(path)
    if not os.path.lexists(path):
        raise PrefDataError(f"grid file {path} does not exist")
    check_regular_file(path, "grid file")  # a folder, a FIFO or a device is refused before it is opened
    size = path.stat().st_size
    if size > GRID_LIMIT:
        raise PrefDataError(f"grid file {path} holds {size} bytes; a grid is a TOML file of a few kilobytes")
    try:
        doc = tomllib.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        raise PrefDataError(f"grid file {path} is not text (a TOML file is expected; is it a dataset?)") from None
    except tomllib.TOMLDecodeError as e:
        raise PrefDataError(f"grid file {path} is not valid TOML: {' '.join(str(e).split())}") from None
    return parse_grid(doc, default_name=path.stem, out=out, source=path)


def parse_grid(doc: dict, default_name: str = "sweep", out: str | os.PathLike | None = None,
               source: Path | None = None) -> Grid:
    _check_keys("the grid file", doc, {"sweep", "datasets", "grid", "train", "eval", "policy", "offline"})
    sweep = doc.get("sweep", {})
    _check_keys("[sweep]", sweep, _SWEEP_KEYS)
    name = str(sweep.get("name", default_name))
    out_dir = Path(out) if out is not None else Path(sweep.get("out", Path("runs") / "sweeps" / safe_name(name)))
    cache = Path(sweep["cache"]) if "cache" in sweep else out_dir / "datasets"
    datasets = doc.get("datasets")
    if not isinstance(datasets, list) or not datasets:
        raise PrefDataError("grid: no datasets; add at least one [[datasets]] table with env = ... or path = ...")
    axes = doc.get("grid", {})
    for key, values in axes.items():
        if not isinstance(values, list) or not values:
            raise PrefDataError(f"grid: [grid] {key} must be a non-empty list of values, got {values!r}")
    fixed = dict(doc.get("train", {}))
    if "eval" in doc:
        if "eval" in fixed or "eval" in axes:
            raise PrefDataError("grid: 'eval' is the [eval] table, not a training setting")
        fixed["eval"] = doc["eval"]
    if "policy" in doc:
        if "policy" in fixed or "policy" in axes:
            raise PrefDataError("grid: 'policy' is the [policy] table, not a training setting")
        if not isinstance(doc["policy"], dict):
            raise PrefDataError("grid: [policy] must be a table of reward-eval policy settings")
        fixed["policy"] = doc["policy"]
    if "offline" in doc:  # the online cell's offline reward (bench.cells.online)
        if "offline" in fixed or "offline" in axes:
            raise PrefDataError("grid: 'offline' is the [offline] table, not a training setting")
        fixed["offline"] = doc["offline"]
    clash = sorted(set(fixed) & set(axes))
    if clash:
        raise PrefDataError(f"grid: {', '.join(clash)} both fixed in [train] and an axis in [grid]; keep one")
    grid = Grid(name=name, out=out_dir, cache=cache, cell_module=str(sweep.get("cell", DEFAULT_CELL)),
                datasets=datasets, axes=axes, fixed=fixed, source=source)
    grid.cells = expand(grid)
    return grid


def _source_key(where: str, env: str, options: dict) -> str:
    from prefdata.sources import resolve

    try:
        source = resolve(env, **options)
    except TypeError as e:
        raise PrefDataError(f"grid: {where}: bad env_options for {env!r}: {e}") from None
    return content_key(source.describe())


def _dataset_entries(grid: Grid) -> list[tuple[str, dict]]:
    from prefdata.format import file_hash

    entries, names, sources = [], set(), {}
    for k, entry in enumerate(grid.datasets):
        where = f"[[datasets]] #{k + 1}"
        if not isinstance(entry, dict):
            raise PrefDataError(f"grid: {where} must be a table")
        if ("env" in entry) == ("path" in entry):
            raise PrefDataError(f"grid: {where} needs exactly one of env = (a recipe) or path = (a file)")
        if "path" in entry:
            _check_keys(where, entry, _FILE_KEYS)
            p = Path(entry["path"])
            if not p.is_file():
                raise PrefDataError(f"grid: {where}: dataset file {p} does not exist")
            info: dict[str, Any] = {"path": str(p), "path_hash": file_hash(p)}
            name = str(entry.get("name", p.stem))
        else:
            _check_keys(where, entry, _RECIPE_KEYS)
            options = entry.get("env_options", {})
            if not isinstance(options, dict):
                raise PrefDataError(f"grid: {where}: env_options must be a table")
            info = {"env": str(entry["env"]), "n": _int(f"{where} n", entry.get("n", 1000), 1),
                    "segment_length": (None if entry.get("segment_length") is None
                                       else _int(f"{where} segment_length", entry["segment_length"], 1)),
                    "episodes": (None if entry.get("episodes") is None
                                 else _int(f"{where} episodes", entry["episodes"], 1)),
                    "heldout": _int(f"{where} heldout", entry.get("heldout", 100), 0),
                    "env_options": tuple(sorted(options.items()))}
            source = (info["env"], canonical_json(options))
            if source not in sources:
                sources[source] = _source_key(where, info["env"], options)
            info["source_key"] = sources[source]
            name = str(entry.get("name", entry["env"]))
        if name in names:
            raise PrefDataError(f"grid: two datasets are named {name!r}; give each a distinct name =")
        names.add(name)
        entries.append((name, info))
    return entries


def _dataset_spec(name: str, info: dict, teacher: str | None, data_seed: int) -> DatasetSpec:
    if "path" in info:
        return DatasetSpec(name=name, path=info["path"], path_hash=info["path_hash"], teacher=teacher,
                           seed=data_seed)
    pool = PoolRecipe(seed=data_seed, **info)
    return DatasetSpec(name=name, pool=pool, teacher="oracle" if teacher is None else teacher, seed=data_seed)


def expand(grid: Grid) -> list[Cell]:
    """The product datasets x teacher x data_seed x the other axes, in file order."""
    entries = _dataset_entries(grid)
    teachers = grid.axes.get("teacher", [None])
    for t in grid.axes.get("teacher", []):
        if not isinstance(t, str):
            raise PrefDataError(f"grid: teachers are spec strings such as 'mistake', got {t!r}")
        parse_teacher(t)
    data_seeds = grid.axes.get("data_seed", [0])
    follow_seed = data_seeds == ["seed"]
    if not follow_seed:
        for s in data_seeds:
            _int("[grid] data_seed", s, 0)
    if follow_seed and "seed" not in grid.axes:
        raise PrefDataError("grid: data_seed = [\"seed\"] needs a seed axis in [grid]")
    train_axes = {k: v for k, v in grid.axes.items() if k not in DATA_AXES}
    module = grid.cell_function()
    cells: list[Cell] = []
    seen: dict[str, int] = {}
    combos = itertools.product(entries, teachers, [None] if follow_seed else data_seeds,
                               *train_axes.values())
    for index, (entry, teacher, data_seed, *values) in enumerate(combos):
        name, info = entry
        params = dict(grid.fixed)
        params.update(zip(train_axes, values))
        if follow_seed:
            data_seed = _int("[grid] seed", params["seed"], 0)
        dataset = _dataset_spec(name, info, teacher, data_seed)
        config = module.resolve(params)
        key = content_key({"cell": cell_key_name(grid.cell_module), "dataset": dataset.key, "config": config})
        if key in seen:
            raise PrefDataError(f"grid: cells {seen[key] + 1} and {index + 1} are identical (same dataset and "
                                "config); remove the duplicate axis value")
        seen[key] = index
        axes = {"dataset": name}
        if "teacher" in grid.axes:
            axes["teacher"] = teacher
        if "data_seed" in grid.axes and not follow_seed:
            axes["data_seed"] = data_seed
        axes.update(zip(train_axes, values))
        cells.append(Cell(index=index, axes=axes, dataset=dataset, config=config, key=key))
    return cells
