"""Run a grid of cells, each a train-and-evaluate run, resumably, on an engine (local or Ray).

Layout of a sweep folder::

    OUT/grid.json            the expanded grid: every cell's axes, dataset and resolved config
    OUT/datasets/            generated datasets by content key (unless [sweep] cache says elsewhere)
    OUT/cells/LABEL-KEY/     cell.json (its config), work/ (the cell function's files),
                             result.json (written last, atomically: the done marker), error.json
    OUT/shared/              runs several cells would otherwise repeat, for a cell function that takes
                             ``shared`` (each a pure function of its own key: the online cell's start)
    OUT/results.jsonl        one line per cell in grid order: done, failed or pending
    OUT/table.md, table.json the results table, rewritten after every cell
    OUT/*.png                the grid's plots, at the end

A cell whose result.json exists is never run again; a failed cell is tried again on the next run.
A cell's result depends only on its config: every random stream is seeded from it and every worker
computes on one thread, so engines and worker counts give the same table.
"""

from __future__ import annotations

import contextlib
import inspect
import json
import math
import os
import platform
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from bench.data import dataset_path, ensure_dataset
from bench.engine import Outcome, never, open_engine
from bench.grid import Cell, DatasetSpec, Grid, load_cell_module, safe_name
from bench.reports.sweep import write_plots, write_tables
from eval.results_log import load_results
from prefdata.common.atomic import atomic_path
from prefdata.common.errors import PrefDataError
from prefdata.common.machine import cpu_name
from prefdata.common.readers import check
from prefdata.common.runfolder import RunFolder
from prefdata.common.runfolder import write_json as write_json_file

RESULT = "result.json"
ERROR = "error.json"
CONFIG = "cell.json"
WORK = "work"
SHARED = "shared"
LOCK = ".lock"


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as JSON atomically, replacing ``path``."""
    write_json_file(path, obj, indent=1, allow_nan=True)


def cell_folder(path: Path) -> RunFolder:
    """A cell's run folder: result.json is its summary, written last."""
    return RunFolder(path, "sweep-cell", (CONFIG, WORK, ERROR), summary=RESULT)


def open_cell(grid: Grid, cell: Cell) -> RunFolder:
    """A cell's run folder, made (marker, INCOMPLETE) where it is not one yet, with its cell.json."""
    folder = cell_folder(cell_dir(grid, cell))
    if not folder.is_ours():
        folder.create("the cell has not finished; rerun `reward-sweep` to run it")
    write_json(folder / CONFIG, _describe(cell))
    return folder


def read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None


def cell_dir(grid: Grid, cell: Cell) -> Path:
    """The cell's folder. Folders are found by the key suffix of their name, not by the label: the label
    follows the grid's axis order, the key does not, so reordering a grid's axes keeps its finished cells."""
    cells = grid.out / "cells"
    found = sorted(cells.glob(f"*-{cell.key[:12]}")) if cells.is_dir() else []
    if len(found) > 1:  # which one holds the cell is not guessed, even when one has today's name
        raise PrefDataError(f"{len(found)} cell folders in {cells} share the key {cell.key[:12]} "
                            f"({', '.join(f.name for f in found)}); keep one")
    return found[0] if found else cells / cell.dirname


def _describe(cell: Cell) -> dict:
    return {"index": cell.index, "key": cell.key, "label": cell.label, "axes": cell.axes,
            "dataset": cell.dataset.to_dict(), "config": cell.config}


@dataclass
class CellTask:
    """What a worker needs to run one cell (picklable; paths as strings)."""

    cell: Cell
    cell_module: str
    dir: str
    cache: str
    shared: str | None = None


def execute_cell(task: CellTask) -> dict:
    """Build the cell's dataset if missing, run the cell function, write the done marker last."""
    start = time.perf_counter()
    module = load_cell_module(task.cell_module)
    out = Path(task.dir)
    dataset = ensure_dataset(Path(task.cache), task.cell.dataset)
    workdir = out / WORK
    workdir.mkdir(parents=True, exist_ok=True)
    if task.shared is not None and "shared" in inspect.signature(module.run).parameters:
        metrics = module.run(dataset, task.cell.config, workdir, shared=Path(task.shared))
    else:
        metrics = module.run(dataset, task.cell.config, workdir)
    bad = [k for k, v in metrics.items() if isinstance(v, bool) or not isinstance(v, (int, float))]
    if bad:
        raise PrefDataError(f"cell function {task.cell_module}.run returned non-numeric metrics: {', '.join(bad)}")
    record = {**_describe(task.cell), "status": "done", "metrics": metrics, "dataset_file": str(dataset),
              "wall_s": round(time.perf_counter() - start, 3), "host": platform.node(), "cpu": cpu_name(), "pid": os.getpid()}
    cell_folder(out).finish(record, indent=1, allow_nan=True)
    (out / ERROR).unlink(missing_ok=True)
    return record


def prepare_datasets(arg: tuple[str, list[DatasetSpec]]) -> list[str]:
    """Build a group of datasets that share one pool (the pool first, then each teacher's labels)."""
    cache, specs = arg
    return [str(ensure_dataset(Path(cache), spec)) for spec in specs]


def load_records(grid: Grid) -> dict[str, dict]:
    """Each cell's current record: its result.json, else its error.json, else pending."""
    records = {}
    for cell in grid.cells:
        d = cell_dir(grid, cell)
        records[cell.key] = (read_json(d / RESULT) or read_json(d / ERROR)
                             or {**_describe(cell), "status": "pending"})
    return records


def _failure(cell: Cell, outcome: Outcome, stage: str) -> dict:
    return {**_describe(cell), "status": "failed", "stage": stage, "error": outcome.error,
            "traceback": outcome.traceback}


def _dataset_groups(grid: Grid, cells: list[Cell]) -> list[tuple[str, list[DatasetSpec]]]:
    """Datasets still to build, grouped by the pool (or file) they come from."""
    groups: dict[str, dict[str, DatasetSpec]] = {}
    for cell in cells:
        spec = cell.dataset
        if dataset_path(grid.cache, spec).exists():
            continue
        base = spec.pool.key if spec.pool is not None else str(spec.path)
        groups.setdefault(base, {})[spec.key] = spec
    return [(str(grid.cache), list(specs.values())) for specs in groups.values()]


def write_results(grid: Grid, records: dict[str, dict]) -> None:
    with atomic_path(grid.out / "results.jsonl", force=True) as tmp:
        with open(tmp, "w") as f:
            for cell in grid.cells:
                f.write(json.dumps(records[cell.key], allow_nan=True) + "\n")


def write_outputs(grid: Grid, records: dict[str, dict], plots: bool = False) -> None:
    """results.jsonl, table.md and table.json; with ``plots``, the PNGs too."""
    write_results(grid, records)
    t = write_tables(grid, records)
    if plots:
        write_plots(grid, t)


class TableThrottle:
    """Rewrites the table after a cell unless that would spend more than a tenth of the driver's
    time on it: the bootstrap of a 500-cell table takes seconds, cells of a tiny grid less.
    results.jsonl is written after every cell regardless, and ``reward-sweep status`` is always current."""

    def __init__(self) -> None:
        self.cost = 0.0
        self.last = -math.inf

    def after_cell(self, write) -> None:
        now = time.monotonic()
        if now - self.last >= 9 * self.cost:
            write()
            self.last = time.monotonic()
            self.cost = self.last - now


@contextlib.contextmanager
def sweep_lock(out: Path) -> Iterator[None]:
    """One driver per sweep folder: two at once would run the same cells twice. A lock left by a
    driver that died on this machine is taken over; one from another machine must be removed by hand."""
    lock = out / LOCK
    me = {"host": platform.node(), "pid": os.getpid()}
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            holder = _lock_holder(lock)
            if holder is None or holder.get("host") == me["host"] and not _alive(int(holder.get("pid", 0))):
                lock.unlink(missing_ok=True)
                continue
            raise PrefDataError(f"another reward-sweep ({holder.get('host')}, pid {holder.get('pid')}) is running "
                                f"the sweep in {out}; wait for it, or delete {lock} if it is gone") from None
        try:
            with os.fdopen(fd, "w") as f:
                json.dump(me, f)
        except BaseException:  # a full disk: no lock that names nobody is left behind
            lock.unlink(missing_ok=True)
            raise
        break
    try:
        yield
    finally:
        lock.unlink(missing_ok=True)


def _lock_holder(lock: Path, settle_s: float = 10.0) -> dict | None:
    """Who holds the lock; None for a lock that names nobody and is older than ``settle_s`` (its
    driver died between creating and writing it), which is taken over. A younger one is a driver
    starting this very moment."""
    try:
        holder = json.loads(lock.read_text())
        if isinstance(holder, dict):
            return holder
    except (OSError, ValueError):
        pass
    try:
        age = time.time() - lock.stat().st_mtime
    except FileNotFoundError:
        return None
    return None if age > settle_s else {"host": "a driver starting now", "pid": "?"}


def _alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def run_sweep(grid: Grid, engine: str = "local", workers: int | None = None, progress: bool = False,
              stop: Callable[[], bool] | None = None) -> dict[str, dict]:
    """Run every cell of ``grid`` that has no done marker; return every cell's record by key. Once
    ``stop()`` holds (``reward-sweep --drain-after``) no dataset or cell starts: those in flight
    finish and are recorded, the others stay pending, as after an interruption."""
    # What the tables and plots import, imported now rather than when the first cell ends: a sweep runs
    # for hours, and a module first imported then would be whatever its source is by then (a checkout
    # edited meanwhile gave an ImportError and a stopped sweep).
    import eval.cli  # noqa: F401
    import eval.compare  # noqa: F401

    grid.out.mkdir(parents=True, exist_ok=True)
    with sweep_lock(grid.out):
        return _run_unlocked(grid, engine, workers, progress, stop or never)


def _run_unlocked(grid: Grid, engine: str, workers: int | None, progress: bool,
                  stop: Callable[[], bool]) -> dict[str, dict]:
    write_json(grid.out / "grid.json", {"name": grid.name, "source": str(grid.source), "cell": grid.cell_module,
                                        "cache": str(grid.cache), "cells": [_describe(c) for c in grid.cells]})
    records = load_records(grid)
    todo = [c for c in grid.cells if records[c.key]["status"] != "done"]
    for cell in todo:
        open_cell(grid, cell)
    with open_engine(engine, workers) as run:
        groups = _dataset_groups(grid, todo)
        failed_data: set[str] = set()
        bar = tqdm(total=len(groups), desc="datasets", unit="pool", disable=not progress or not groups)
        for i, outcome in run(prepare_datasets, groups, stop):
            bar.update()
            if not outcome.ok:
                broken = {s.key for s in groups[i][1]}
                failed_data |= broken
                for cell in todo:
                    if cell.dataset.key in broken:
                        records[cell.key] = _failure(cell, outcome, "dataset")
                        write_json(cell_dir(grid, cell) / ERROR, records[cell.key])
        bar.close()
        runnable = [c for c in todo if c.dataset.key not in failed_data]
        tasks = [CellTask(c, grid.cell_module, str(cell_dir(grid, c)), str(grid.cache), str(grid.out / SHARED))
                 for c in runnable]
        throttle = TableThrottle()
        bar = tqdm(total=len(tasks), desc=f"cells ({engine})", unit="cell", disable=not progress)
        for i, outcome in run(execute_cell, tasks, stop):
            cell = runnable[i]
            d = cell_dir(grid, cell)
            if outcome.ok:
                records[cell.key] = outcome.value
                if not (d / RESULT).exists():  # the worker's machine does not share this folder
                    cell_folder(d).finish(outcome.value, indent=1, allow_nan=True)
            else:
                records[cell.key] = _failure(cell, outcome, "cell")
                write_json(d / ERROR, records[cell.key])
            bar.update()
            bar.set_postfix(failed=sum(r["status"] == "failed" for r in records.values()))
            write_results(grid, records)
            throttle.after_cell(lambda: write_tables(grid, records))
        bar.close()
    write_outputs(grid, records, plots=True)
    return records


def read_results_log(path: Path) -> list[dict]:
    """The records of a results.jsonl, checked as the reports check them, each with its cell's key."""
    records = load_results(path)
    for n, r in enumerate(records, 1):
        check(r, {"key": str}, f"{path} (record {n})")
    return records


def adopt_results(grid: Grid, log: Path, rerun: Sequence[tuple[str, str]] = ()) -> dict[str, int]:
    """Mark done the cells of ``grid`` that a results log (one committed from an earlier run of the
    same grid, say) records as done: their result.json is that record, with ``adopted_from`` added,
    so the next run skips them. A cell is matched by its key, the content hash of its whole config,
    so a record from a cell whose settings have changed since matches nothing. Cells already done
    here are left as they are. Everything is checked before anything is written.

    ``rerun`` lists ``(axis, value)`` pairs: a cell whose axis has that value is not adopted, so the
    next run trains it again, to check that a logged result reproduces. The value is matched as the
    grid file writes it (``true``, ``0.001``), as Python prints it, or as the cell's label writes it
    (``mistake_eps=0.2`` for ``mistake,eps=0.2``). Each pair must name an axis of the grid and a
    value some cell has. A cell to train again that is done here already with the logged result
    (adopted, or the very run the log recorded: this is the folder that trained it) is refused:
    the rerun goes to a fresh ``--out``."""
    rerun = [(str(a), str(v)) for a, v in rerun]
    for axis, value in rerun:
        if not any(axis in c.axes for c in grid.cells):
            raise PrefDataError(f"--rerun {axis}={value}: {axis!r} is not an axis of grid {grid.name} "
                                f"(its axes: {', '.join(_axis_names(grid))})")
        if not any(axis in c.axes and value in _spellings(c.axes[axis]) for c in grid.cells):
            values = dict.fromkeys(str(c.axes[axis]) for c in grid.cells if axis in c.axes)
            raise PrefDataError(f"--rerun {axis}={value}: no cell of grid {grid.name} has {axis} {value!r} "
                                f"(its values: {', '.join(values)})")

    def again(cell: Cell) -> bool:
        return any(axis in cell.axes and value in _spellings(cell.axes[axis]) for axis, value in rerun)

    done = {r["key"]: r for r in read_results_log(log) if r.get("status") == "done"}
    grid.out.mkdir(parents=True, exist_ok=True)
    with sweep_lock(grid.out):
        records = load_records(grid)
        keys = {c.key for c in grid.cells}
        for cell in grid.cells:
            here = records[cell.key]
            if rerun and again(cell) and cell.key in done and here["status"] == "done" and (
                    "adopted_from" in here or same_run(here, done[cell.key])):
                raise PrefDataError(f"--rerun: cell {cell.label} is done in {grid.out} already with the result "
                                    f"{log} records ({'adopted' if 'adopted_from' in here else 'trained here'}); "
                                    "give a fresh --out to train it again")
        logged = [c for c in grid.cells if c.key in done and records[c.key]["status"] != "done"]
        adopt = [c for c in logged if not again(c)]
        for cell in adopt:
            folder = cell_folder(cell_dir(grid, cell))
            folder.check_is_folder()
            folder.check_no_links()
        for cell in adopt:
            folder = open_cell(grid, cell)
            records[cell.key] = {**done[cell.key], "adopted_from": str(log)}
            folder.finish(records[cell.key], indent=1, allow_nan=True)
            (folder / ERROR).unlink(missing_ok=True)
        write_outputs(grid, records)
    return {"adopted": len(adopt), "left_to_rerun": len(logged) - len(adopt),
            "already_done": sum(1 for k in done if k in keys) - len(logged),
            "not_in_grid": sum(1 for k in done if k not in keys)}


def same_run(a: dict, b: dict) -> bool:
    """Whether two done records of a cell are one run (the same host, process and wall time), not a
    rerun: a record copied from one log into another."""
    fields = ("host", "pid", "wall_s")
    return all(f in a and f in b for f in fields) and all(a[f] == b[f] for f in fields)


def _spellings(value: object) -> set[str]:
    """How a user may write an axis value: as the grid file (TOML), as Python prints it, as the label."""
    text = str(value)
    out = {text, safe_name(text)}
    if isinstance(value, bool):
        out.add(text.lower())
    elif isinstance(value, float):
        out |= {repr(value), format(value, "g")}
    return out


def _axis_names(grid: Grid) -> list[str]:
    return list(dict.fromkeys(a for c in grid.cells for a in c.axes))


def counts(records: dict[str, dict]) -> dict[str, int]:
    out = {"done": 0, "failed": 0, "pending": 0}
    for r in records.values():
        out[r["status"]] += 1
    return out

