"""The run pattern of every command that trains a policy (``prefdata train-policy``, ``reward-eval
policy``, ``pebble-finetune``), written once, as Stable-Baselines3's ``learn()`` is: one loop owns the
set-up, the resume, the stepping, the evaluations, the checkpoints and the end; a command fills in
its steps.

1. ``TrainingRun.open`` (a class method, before anything is built): create the run folder, or reopen
   it with ``resume`` (``force`` replaces it). A folder of another command, one holding a link, a
   damaged checkpoint, a pickle checkpoint of an older version or a run of other settings is refused
   here, with nothing changed (``prefdata.common.runfolder``). Returns the checkpoint to restore.
2. ``execute`` on the built run: the checkpoint restored (``restore``; one this version cannot
   continue is refused before any file changes), ``config.json``, or a fresh start (``start``); the
   folder marked unfinished again (a finished run extended to more steps is unfinished); then the
   step loop up to ``total``:

       advance()                          one unit of work: an episode, or one update
       evaluate()  if evaluation_due()    every ``eval_every`` and at the end, once
       checkpoint  if checkpoint_due()    every ``checkpoint_every`` and at the end (and when pausing)
       stop        after ``pause_after`` units of this invocation (a clean kill: resume goes on)

   and at the end the last evaluation if the loop's did not fall there, ``summarize`` (the outputs
   of a finished run) and ``summary.json`` last.

A checkpoint holds everything the rest of the run depends on (``state``, plus the checkpoint
version and the wall time so far), and is taken only where the unit of work ends, so a run restored
from it continues exactly as the uninterrupted one. A command whose evaluations fall inside its unit
(pebble-finetune evaluates before the step they fall on, mid-episode) sets ``evaluates_inside_units``
and calls ``evaluation_due`` there itself; its last evaluation then comes after the last checkpoint,
so a finished run extended to more steps evaluates exactly where the longer run would.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, ClassVar

from prefdata.common.checkpoint import check_tree, load_state, save_state
from prefdata.common.errors import PrefDataError
from prefdata.common.runfolder import CHECKPOINT, RunFolder, read_json, settings_that_differ, write_json

CONFIG = "config.json"


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """PyTorch's intra-op threads set to ``n`` for a run, and given back after it."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


class TrainingRun:
    """One run of a command that trains, in its run folder ``out``: ``total`` units of work, an
    evaluation every ``eval_every`` units (None: the command says when, ``evaluation_due``), a
    checkpoint every ``checkpoint_every``, a stop after ``pause_after`` units of this invocation.
    Building one touches no file; ``execute`` runs it."""

    kind: ClassVar[str]
    """The command, as the folder's marker names it."""
    files: ClassVar[tuple[str, ...]]
    """Every entry the command writes in its folder."""
    note: ClassVar[str]
    """The INCOMPLETE flag's text: how to continue the run."""
    checkpoint_version: ClassVar[int]
    """The layout of the command's checkpoint; a checkpoint of another is refused, never guessed at."""
    restart: ClassVar[str] = "start the run over in another --out"
    """What a user does with a checkpoint this version cannot continue (ends those refusals)."""
    pickle_checkpoint: ClassVar[str | None] = None
    """Where versions before the pickle-free checkpoint kept theirs: refused, never loaded."""
    log_file: ClassVar[str | None] = None
    """The folder's log, one timestamped line per event, where the command keeps one."""
    unit: ClassVar[str] = "step"
    """What the progress bar counts."""
    evaluates_inside_units: ClassVar[bool] = False
    """Evaluations fall inside a unit of work, where the command makes them (see the module's docstring)."""

    def __init__(self, out: str | os.PathLike, total: int, checkpoint_every: int, pause_after: int | None,
                 eval_every: int | None = None, progress: bool = False, title: str = ""):
        self.folder = self.folder_at(out)
        self.total, self.eval_every, self.checkpoint_every = total, eval_every, checkpoint_every
        self.pause_after, self.progress, self.title = pause_after, progress, title
        self.last_checkpoint = 0
        """The position of the last checkpoint written or restored."""
        self.wall_before = 0.0
        """Seconds the run took in earlier invocations (from the checkpoint)."""
        self._started = time.perf_counter()
        self.first_position = 0
        """The position this invocation started from."""
        self._bar: Any = None

    # -- what a command fills in
    @property
    def position(self) -> int:
        """Units of work done (environment steps, or updates)."""
        raise NotImplementedError

    def advance(self) -> None:
        """One unit of work."""
        raise NotImplementedError

    def evaluate(self) -> None:
        """Evaluate the policy at this position and record it."""
        raise NotImplementedError

    def evaluated(self) -> bool:
        """Whether the last recorded evaluation is at this position."""
        raise NotImplementedError

    def state(self) -> dict:
        """Everything the rest of the run depends on, for the checkpoint."""
        raise NotImplementedError

    def restore(self, state: dict, source: Path) -> None:
        """Continue from ``state``, read from the checkpoint ``source`` (check what it holds there)."""
        raise NotImplementedError

    def start(self) -> None:
        """What a run does once, before its first unit (the random-policy reference)."""

    def config_json(self) -> dict:
        """What ``config.json`` holds: the resolved settings."""
        raise NotImplementedError

    def summarize(self) -> dict:
        """Write the outputs of a finished run beside its checkpoint; returns the summary."""
        raise NotImplementedError

    def checkpointed(self, state: dict) -> None:
        """Called after every checkpoint with what it holds."""

    @classmethod
    def stored_identity(cls, stored: dict) -> dict:
        """The settings that define the run, from its ``config.json``."""
        identity = stored.get("identity", {})
        return identity if isinstance(identity, dict) else {}

    # -- when things happen
    def evaluation_due(self) -> bool:
        """Every ``eval_every`` units and at the end, once."""
        return (self.eval_every is not None and not self.evaluated()
                and (self.position % self.eval_every == 0 or self.position >= self.total))

    def checkpoint_due(self) -> bool:
        """``checkpoint_every`` units after the last checkpoint, and at the end."""
        return self.position - self.last_checkpoint >= self.checkpoint_every or self.position >= self.total

    # -- the pattern
    @classmethod
    def folder_at(cls, out: str | os.PathLike) -> RunFolder:
        return RunFolder(out, cls.kind, cls.files)

    @classmethod
    def open(cls, out: str | os.PathLike, identity: Mapping[str, Any], resume: bool, force: bool) -> Path | None:
        """Create the run folder, or reopen it (see the module's docstring); returns the checkpoint
        to restore (None: a fresh start). ``identity``: the settings that define the run."""
        folder = cls.folder_at(out)
        if folder.open(resume, force, cls.note) == "fresh":
            return None
        checkpoint = folder / CHECKPOINT
        if cls.pickle_checkpoint and not checkpoint.exists() and (folder / cls.pickle_checkpoint).exists():
            raise PrefDataError(f"{folder / cls.pickle_checkpoint} is a pickle checkpoint of an older version, which "
                                f"is never loaded (it could run code); {cls.restart}")
        if (folder / CONFIG).exists():
            stored = read_json(folder / CONFIG)
            diff = settings_that_differ(cls.stored_identity(stored if isinstance(stored, dict) else {}), identity)
            if diff:
                raise PrefDataError(f"{folder.path} holds a run with another configuration ({', '.join(diff)} differ); "
                                    "resume with the same options or use another --out")
        return checkpoint if checkpoint.exists() else None

    def execute(self, checkpoint: Path | None) -> dict:
        """Run to ``total`` from ``checkpoint`` (None: from the start). Returns the summary, or
        ``{"done": False, "step": N, "out": DIR}`` when ``pause_after`` stopped it."""
        self._started = time.perf_counter()
        if checkpoint is not None:
            self.restore(self.read_checkpoint(checkpoint), checkpoint)
        write_json(self.folder / CONFIG, self.config_json(), default=str)
        if checkpoint is None:
            self.start()
        self.last_checkpoint = self.position
        self.folder.mark_incomplete(self.note)
        (self.folder / self.folder.summary).unlink(missing_ok=True)
        if not self._steps():
            return {"done": False, "step": self.position, "out": str(self.folder.path)}
        summary = self.summarize()
        self.folder.finish(summary, default=str)
        return summary

    def _steps(self) -> bool:
        """The step loop (see the module's docstring). False when paused."""
        from tqdm import tqdm

        begin = self.first_position = self.position
        self._bar = tqdm(total=self.total, initial=begin, disable=not self.progress, unit=self.unit, desc=self.title)
        try:
            while self.position < self.total:
                before = self.position
                self.advance()
                self._bar.update(self.position - before)
                pause = (self.pause_after is not None and self.position - begin >= self.pause_after
                         and self.position < self.total)
                if not self.evaluates_inside_units and self.evaluation_due():
                    self.evaluate()
                if pause or self.checkpoint_due():
                    self.save_checkpoint()
                if pause:
                    self.log("paused")
                    return False
        finally:
            self._bar.close()
            self._bar = None
        if not self.evaluated():
            self.evaluate()
        return True

    # -- what the loop and the commands share
    def save_checkpoint(self) -> None:
        state = {**self.state(), "version": self.checkpoint_version, "wall_s": self.wall_s()}
        save_state(self.folder / CHECKPOINT, state)
        self.last_checkpoint = self.position
        self.checkpointed(state)

    def read_checkpoint(self, path: Path) -> dict:
        """A checkpoint of this command and version (else a PrefDataError naming it); sets the wall
        time of the earlier invocations."""
        try:
            state = load_state(path)
        except PrefDataError as e:
            raise PrefDataError(f"{e}; {self.restart}") from None
        if not isinstance(state, dict) or not isinstance(state.get("version"), int):
            raise PrefDataError(f"{path} is not a {self.kind} checkpoint; {self.restart}")
        if state["version"] != self.checkpoint_version:
            raise PrefDataError(f"{path} was written by another version of prefdata (checkpoint version "
                                f"{state['version']}, this one reads {self.checkpoint_version}); {self.restart}")
        wall = {"wall_s": state.get("wall_s", 0.0)}
        check_tree(wall, {"wall_s": (float, 0, None)}, path)
        self.wall_before = float(wall["wall_s"])
        return state

    def wall_s(self) -> float:
        """Seconds of wall time the run has taken, summed over its invocations."""
        return self.wall_before + time.perf_counter() - self._started

    def log(self, message: str) -> None:
        if self.log_file is not None:
            self.folder.append(self.log_file, f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {message}\n")

    def show(self, **values: Any) -> None:
        """Values beside the progress bar, while the loop runs."""
        if self._bar is not None:
            self._bar.set_postfix(**values)
