"""The run folder every long command writes (reward-train, train-policy, pebble-finetune, sweep cells).

- Created with a marker file, ``.prefdata-run``: JSON naming the command (``kind``) and every file
  and subfolder the command writes there. Only a folder carrying it is ever resumed or replaced, and
  ``--force`` removes only the entries the marker lists (and their temporaries): a folder holding
  anything else is refused with a message naming what is in the way, and nothing is deleted.
- ``INCOMPLETE`` is present while the run is unfinished (a killed run keeps it); ``summary.json`` is
  written last and marks a finished run.
- The identity check on resume compares the stored config with the new one, except the settings a
  resumed run may change (when to stop or save), and names the settings that differ.
- Files are written by ``write_json`` and ``prefdata.common.checkpoint.save_state`` (pickle-free
  safetensors): temporary file, fsync, rename, so a kill leaves the previous good version.
- No link is followed out of the folder: before a run is resumed or replaced, every entry the marker
  names (the marker included, and what the listed subfolders hold) must be a regular file or a real
  folder; a symbolic link, a FIFO or a device there is refused with one line naming it, before any
  file is touched. ``append`` and ``read_text`` open the folder's files with ``O_NOFOLLOW``, so a link
  planted later is refused too, never written through. A damaged checkpoint is refused at the same
  time, before a finished run's summary could be dropped.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from prefdata.common.atomic import atomic_path, temporaries
from prefdata.common.errors import PrefDataError
from prefdata.common.paths import append_inside, link_or_special, read_inside

MARKER, INCOMPLETE, SUMMARY = ".prefdata-run", "INCOMPLETE", "summary.json"
CHECKPOINT = "checkpoint.safetensors"
"""The checkpoint's name in every run folder that keeps one; checked on resume (``check_resumable``)."""
_MAX_DEPTH = 3
_MARKER_BYTES = 1 << 20


def write_json(path: str | os.PathLike, obj: Any, indent: int | None = 2, **dump_options: Any) -> None:
    """Write ``obj`` as JSON, replacing ``path`` atomically."""
    with atomic_path(path, force=True) as tmp:
        tmp.write_text(json.dumps(obj, indent=indent, **dump_options) + "\n")


def read_json(path: str | os.PathLike) -> Any:
    """A JSON file a run wrote (never through a link, never a FIFO); a PrefDataError naming it when
    it is unreadable."""
    try:
        return json.loads(read_inside(path))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PrefDataError(f"{path}: unreadable ({e})") from None


def _problems_below(folder: Path, names: Iterable[str], depth: int) -> list[str]:
    """Entries among ``names`` of ``folder`` (and, inside real subfolders, every entry) that are not
    a regular file or a real folder, as 'PATH is a symbolic link to X'."""
    problems = []
    for name in names:
        entry = folder / name
        problem = link_or_special(entry)
        if problem is not None:
            problems.append(f"{entry} is {problem}")
        elif entry.is_dir() and depth < _MAX_DEPTH:
            problems += _problems_below(entry, sorted(p.name for p in entry.iterdir()), depth + 1)
    return problems


def settings_that_differ(old: Mapping[str, Any], new: Mapping[str, Any], may_change: Iterable[str] = ()) -> list[str]:
    """The keys whose values differ between two configs, leaving out those in ``may_change``."""
    skip = set(may_change)
    return sorted(k for k in set(old) | set(new) if k not in skip and old.get(k) != new.get(k))


class RunFolder:
    """The folder ``path`` of one run of command ``kind``, which writes the entries ``files`` there
    (names of files and of subfolders that are run folders themselves); ``summary`` is the file
    written last, when the run has finished."""

    def __init__(self, path: str | os.PathLike, kind: str, files: Iterable[str], summary: str = SUMMARY):
        self.path, self.kind, self.summary = Path(path), kind, summary
        self.files = sorted(set(files) | {INCOMPLETE, summary})

    def __truediv__(self, name: str) -> Path:
        return self.path / name

    def marker(self) -> dict | None:
        """The marker's content, or None when the folder carries none."""
        try:
            marker = json.loads(read_inside(self.path / MARKER, limit=_MARKER_BYTES))
        except (OSError, PrefDataError, UnicodeDecodeError, json.JSONDecodeError):
            return None
        return marker if isinstance(marker, dict) else None

    def is_ours(self) -> bool:
        marker = self.marker()
        return marker is not None and marker.get("kind") == self.kind

    def is_empty(self) -> bool:
        return not self.path.exists() or (self.path.is_dir() and not any(self.path.iterdir()))

    def check_is_folder(self) -> None:
        if self.path.exists() and not self.path.is_dir():
            raise PrefDataError(f"{self.path} exists and is not a folder")

    def link_problems(self) -> list[str]:
        """The marker and the listed entries that are links, FIFOs, devices or sockets (and such
        entries inside the listed subfolders): what a command must never open, append to or replace."""
        if not self.path.is_dir():
            return []
        return _problems_below(self.path, [MARKER, *self.files], 1)

    def check_no_links(self) -> None:
        """Refuse a folder holding a link or a special file where the run keeps its files."""
        problems = self.link_problems()
        if problems:
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            raise PrefDataError(f"{problems[0]}{more}; a run folder holds only its own regular files, so "
                                f"{self.kind} follows no link out of it: remove it or choose another --out")

    def check_resumable(self) -> None:
        """Refuse a folder this command did not make, one holding a link or a special file among
        its files, and one whose checkpoint is damaged (checked before anything is changed)."""
        self.check_no_links()
        if not self.is_ours():
            raise PrefDataError(f"{self.path} is not a run folder of {self.kind} (no {MARKER} marker); "
                                "nothing to resume: choose another --out")
        if CHECKPOINT in self.files and (self.path / CHECKPOINT).exists():
            from prefdata.common.checkpoint import check_state_file

            check_state_file(self.path / CHECKPOINT, advice="start the run again in another --out (or, where the "
                                                            "command has it, with --force)")

    def _foreign_entries(self) -> list[str]:
        """Entries ``remove`` would not delete: not listed in the marker, or a listed subfolder that
        is not a run folder itself (or holds foreign entries)."""
        marker = self.marker()
        if marker is None:
            return [f"no {MARKER} marker"]
        listed = set(marker.get("files", []))
        temps = {t.name for name in listed | {MARKER} for t in temporaries(self.path / name)}
        foreign = []
        for entry in sorted(self.path.iterdir()):
            if entry.name == MARKER or entry.name in temps:
                continue
            if entry.name not in listed or link_or_special(entry) is not None:
                foreign.append(entry.name)
            elif entry.is_dir() and not entry.is_symlink():
                foreign += [f"{entry.name}/{name}" for name in RunFolder(entry, "", ())._foreign_entries()]
        return foreign

    def remove(self) -> None:
        """Delete the run (for --force): only a folder carrying the marker, and only when every entry
        is one the project wrote; otherwise a PrefDataError naming what is in the way."""
        if self.path.is_symlink():
            raise PrefDataError(f"{self.path} is a symbolic link to {os.readlink(self.path)}; --force replaces only a "
                                "real run folder: give the folder itself or choose another --out")
        if not self.is_ours():
            raise PrefDataError(f"{self.path} is not a run folder of {self.kind} (no {MARKER} marker); "
                                "refusing to delete it with --force: choose another --out")
        foreign = self._foreign_entries()
        if foreign:
            raise PrefDataError(f"{self.path} holds {', '.join(foreign)}, which {self.kind} did not write; "
                                "refusing to delete it with --force: move it away or choose another --out")
        shutil.rmtree(self.path)

    def create(self, incomplete_note: str) -> None:
        """A fresh run: the folder, its marker, the INCOMPLETE flag (with ``incomplete_note``: how to
        resume). If either write fails (a full disk), what it made is removed again: a marker without
        its flag would look like a run."""
        made = not self.path.exists()
        self.path.mkdir(parents=True, exist_ok=True)
        try:
            write_json(self.path / MARKER, {"kind": self.kind, "files": self.files})
            self.mark_incomplete(incomplete_note)
        except BaseException:
            for name in (INCOMPLETE, MARKER):
                (self.path / name).unlink(missing_ok=True)
            if made:
                with contextlib.suppress(OSError):
                    self.path.rmdir()
            raise

    def started(self) -> bool:
        """Whether the run wrote anything beyond its marker and INCOMPLETE flag (its config first)."""
        return any((self.path / name).exists() for name in self.files if name != INCOMPLETE)

    def open(self, resume: bool, force: bool, incomplete_note: str) -> str:
        """Create the run, or reopen it. Returns 'fresh' or 'existing' (``resume`` on a folder of
        this command; the caller checks its identity). An existing run without ``resume`` needs
        ``force``, which replaces it (see ``remove``)."""
        self.check_is_folder()
        if not self.is_empty():
            if resume:
                self.check_resumable()
                if self.started():
                    return "existing"
                # stopped before its config was written (a full disk): nothing to continue, so it
                # starts afresh, as the same command would have
                self.remove()
                self.create(incomplete_note)
                return "fresh"
            if not force:
                raise PrefDataError(f"{self.path} already exists; pass --resume to continue it or --force to replace it")
            self.remove()
        self.create(incomplete_note)
        return "fresh"

    def mark_incomplete(self, note: str) -> None:
        """Write the INCOMPLETE flag (replaced atomically: a link there is refused, never followed)."""
        self.write_text(INCOMPLETE, note.rstrip("\n") + "\n")

    def write_text(self, name: str, text: str) -> None:
        """Replace the folder's file ``name`` atomically with ``text`` (a link there is refused)."""
        with atomic_path(self.path / name, force=True) as tmp:
            tmp.write_text(text)

    def append(self, name: str, text: str, sync: bool = False) -> None:
        """Append ``text`` to the folder's file ``name`` (a log, metrics.jsonl), creating it if absent,
        without following a link: a link or a FIFO there is refused, never written through."""
        append_inside(self.path / name, text, sync=sync)

    def read_text(self, name: str) -> str:
        """The folder's file ``name``, read without following a link."""
        return read_inside(self.path / name).decode()

    def finished(self) -> bool:
        return (self.path / self.summary).exists()

    def finish(self, summary: Mapping[str, Any], **dump_options: Any) -> None:
        """The summary file (the completion mark), then drop the INCOMPLETE flag."""
        write_json(self.path / self.summary, dict(summary), **dump_options)
        (self.path / INCOMPLETE).unlink(missing_ok=True)
