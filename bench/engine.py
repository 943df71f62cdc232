"""Where a sweep's tasks run: single-thread worker processes here, or Ray tasks on a cluster.

An engine takes a picklable top-level function, a list of arguments and optionally ``stop`` (once it
returns True no task starts; those in flight finish) and yields ``(index, Outcome)`` as tasks
finish, in any order. A task that raises, or whose worker dies, gives a
failed outcome; the others go on. Each worker runs PyTorch (and the BLAS libraries) on one thread:
on small models several single-thread processes do more work than one multi-thread process.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

from prefdata.common.errors import PrefDataError

ENGINES = ("local", "ray")
_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


@dataclass
class Outcome:
    ok: bool
    value: Any = None
    """The task's return value when ``ok``."""
    error: str = ""
    """One line: the exception type and message, when not ``ok``."""
    traceback: str = ""


def single_thread() -> None:
    """Make this process compute on one thread. PyTorch and the BLAS libraries read these variables
    when first imported, so a worker that never needs PyTorch does not pay for importing it."""
    for var in _THREAD_VARS:
        os.environ[var] = "1"
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def _local_worker(parent: int) -> None:
    """Initialiser of a local worker: one thread, and exit when the sweep's driver is gone, so that
    a killed sweep leaves no worker behind to write into a cell a resumed sweep is running again."""
    single_thread()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-driver").start()


def guarded(fn: Callable, arg: Any) -> Outcome:
    """Run ``fn(arg)`` on one thread, turning an exception into a failed outcome."""
    single_thread()
    try:
        return Outcome(ok=True, value=fn(arg))
    except Exception as e:  # a failing cell is recorded and the sweep goes on
        return Outcome(ok=False, error=f"{type(e).__name__}: {e}", traceback=traceback.format_exc())


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


_DIED = "worker process died (killed or crashed) during this task"


def never() -> bool:
    """The default ``stop`` of an engine's run: every task runs."""
    return False


class LocalPool:
    """Spawned single-thread worker processes (no state inherited from the parent), kept for every
    batch of tasks of a sweep so that each worker imports PyTorch once."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pools: dict[int, ProcessPoolExecutor] = {}

    def _pool(self, size: int) -> ProcessPoolExecutor:
        if size not in self._pools:
            self._pools[size] = ProcessPoolExecutor(max_workers=size, mp_context=get_context("spawn"),
                                                    initializer=_local_worker, initargs=(os.getpid(),))
        return self._pools[size]

    def _drop(self, size: int) -> None:
        self._pools.pop(size).shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        for size in list(self._pools):
            self._drop(size)

    def terminate(self) -> None:
        """Stop now (an interrupted sweep): the cells in flight are lost and run again next time."""
        for pool in self._pools.values():
            for process in list(getattr(pool, "_processes", {}).values()):
                process.terminate()
            pool.shutdown(wait=True, cancel_futures=True)
        self._pools.clear()

    def _batch(self, fn: Callable, args: Sequence, queue: deque, size: int,
               stop: Callable[[], bool]) -> Iterator[tuple[int, Outcome | None]]:
        """Run tasks taken from the front of ``queue`` until it is empty, ``stop()`` holds and nothing
        is in flight, or the pool breaks. Tasks in flight when a worker dies yield None (any of them
        may be the cause); unstarted ones stay queued."""
        pool = self._pool(size)
        running: dict[Future, int] = {}
        while (queue and not stop()) or running:
            while queue and len(running) < size and not stop():
                i = queue.popleft()
                running[pool.submit(guarded, fn, args[i])] = i
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            broken = False
            for future in done:
                i = running.pop(future)
                try:
                    yield i, future.result()
                except BrokenProcessPool:
                    broken = True
                    yield i, None
            if broken:
                for i in running.values():
                    yield i, None
                self._drop(size)
                return

    def run(self, fn: Callable, args: Sequence, stop: Callable[[], bool] = never) -> Iterator[tuple[int, Outcome]]:
        """At most ``workers`` tasks at once. When a worker dies (killed, out of memory, a crash in
        native code) every task in flight is lost; those are rerun one at a time, so only a task
        that kills its worker on its own is failed. Once ``stop()`` holds no task starts: those in
        flight finish, and the unstarted ones are not yielded."""
        queue = deque(range(len(args)))
        while queue and not stop():
            suspects: deque[int] = deque()
            for i, outcome in self._batch(fn, args, queue, self.workers, stop):
                if outcome is None:
                    suspects.append(i)
                else:
                    yield i, outcome
            while suspects and not stop():
                for j, outcome in self._batch(fn, args, suspects, 1, stop):
                    yield j, outcome or Outcome(ok=False, error=_DIED)


def _import_ray():
    try:
        import ray
    except ImportError:
        raise PrefDataError("--engine ray needs Ray: pip install 'prefdata[ray]'") from None
    return ray


def _run_ray(ray, fn: Callable, args: Sequence, workers: int | None,
             stop: Callable[[], bool] = never) -> Iterator[tuple[int, Outcome]]:
    task = ray.remote(num_cpus=1, max_retries=0)(guarded)
    pending = deque(range(len(args)))
    running: dict[Any, int] = {}
    limit = workers or len(args)
    while (pending and not stop()) or running:
        while pending and len(running) < limit and not stop():
            i = pending.popleft()
            running[task.remote(fn, args[i])] = i
        done, _ = ray.wait(list(running), num_returns=1)
        for ref in done:
            i = running.pop(ref)
            try:
                yield i, ray.get(ref)
            except ray.exceptions.RayError as e:
                yield i, Outcome(ok=False, error=f"ray task failed: {type(e).__name__}: {e}")


@contextlib.contextmanager
def open_engine(engine: str, workers: int | None = None) -> Iterator[Callable[..., Iterator[tuple[int, Outcome]]]]:
    """``with open_engine("local", 2) as run: for i, outcome in run(fn, args[, stop]): ...``

    ``ray`` connects to the cluster in RAY_ADDRESS, or starts a local one with ``workers`` CPUs when
    none is set, and shuts it down afterwards; a Ray session the caller started is used as it is.
    Each Ray task asks for one CPU; at most ``workers`` are in flight when given."""
    if engine == "local":
        pool = LocalPool(workers or default_workers())
        try:
            yield pool.run
        except BaseException:
            pool.terminate()
            raise
        pool.close()
        return
    if engine != "ray":
        raise PrefDataError(f"unknown engine {engine!r}; choose one of {', '.join(ENGINES)}")
    ray = _import_ray()
    started = not ray.is_initialized()
    if started:
        if os.environ.get("RAY_ADDRESS"):
            ray.init(address=os.environ["RAY_ADDRESS"])
        else:
            ray.init(num_cpus=workers or default_workers(), include_dashboard=False)
    try:
        def run(fn: Callable, args: Sequence, stop: Callable[[], bool] = never) -> Iterator[tuple[int, Outcome]]:
            return _run_ray(ray, fn, args, workers, stop)

        yield run
    finally:
        if started:
            ray.shutdown()
