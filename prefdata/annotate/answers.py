"""Each annotator's answers: an append-only JSON-lines log beside the dataset.

Every answer is one line, written, flushed and fsynced before the server replies, so a closed
browser or a killed server loses nothing; a line cut short by a crash is dropped when the log is
opened again. One file per annotator, locked while a server writes it, so that two annotators at
once never touch the same file and the same annotator cannot run two servers on one log.

Lines: a header ``{"type": "header", "fingerprint": ...}`` naming the queries the answers belong to,
then ``{"type": "answer", "query", "seg", "answer", "annotator", "time"[, "shown_swapped"]}`` (the
answer always speaks of the segments: left = the first) and
``{"type": "undo", "query", "annotator", "time"}`` events. The current answers are the replay of the
events: an answer sets a query's answer, an undo retracts the most recent remaining answer.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import re
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from prefdata.common.atomic import fsync_path
from prefdata.common.errors import PrefDataError

ANSWERS = ("left", "right", "equal", "skip")
"""What a person can say about a query: the first (left) or second (right) segment is better, they
are equally good, or skip (no label)."""
LABELS = {"left": (1.0, 0.0), "right": (0.0, 1.0), "equal": (0.5, 0.5)}
"""Answer -> label distribution of our format, column 1 = P(second segment preferred)."""
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
LOG_SUFFIX = ".jsonl"


def annotation_dir(dataset: str | os.PathLike) -> Path:
    """Where a dataset's answers and clip cache live: ``DATASET.annotations/`` beside it."""
    dataset = Path(dataset)
    return dataset.with_name(dataset.name + ".annotations")


def check_annotator_name(name: str) -> str:
    if not isinstance(name, str) or not _NAME.match(name):
        raise PrefDataError(f"annotator name {name!r} is not allowed: use 1-64 letters, digits, '_', '.' or '-', "
                            "starting with a letter or digit (it names the answer file)")
    return name


def queries_fingerprint(queries: np.ndarray, seg_episode: np.ndarray, seg_start: np.ndarray,
                        segment_length: int) -> str:
    """A hash of what the queries show: their segments' episodes and starts. queries: (Q, 2) int64;
    seg_episode, seg_start: (M,) int64."""
    h = hashlib.sha256()
    q = np.ascontiguousarray(queries, dtype=np.int64)
    h.update(q.tobytes())
    h.update(np.ascontiguousarray(seg_episode[q.reshape(-1)], dtype=np.int64).tobytes())
    h.update(np.ascontiguousarray(seg_start[q.reshape(-1)], dtype=np.int64).tobytes())
    h.update(str(int(segment_length)).encode())
    return h.hexdigest()


@dataclass(frozen=True)
class Answer:
    """One current answer of one annotator."""

    query: int
    answer: str
    time: str


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def _read_lines(path: Path) -> tuple[list[dict], int]:
    """The complete JSON lines of a log, and the byte length they cover (a torn last line is left out)."""
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    events = []
    for number, line in enumerate(data[:end].splitlines(), 1):
        if not line.strip():
            continue
        try:
            events.append(json.loads(line))
        except json.JSONDecodeError:
            raise PrefDataError(f"{path}: line {number} is not valid JSON; the answer log is damaged") from None
    return events, end


def replay(events: Iterable[dict], path: Path | str = "answers") -> tuple[dict[int, Answer], list[int]]:
    """Current answers from a log's events: ({query: Answer}, queries in answering order)."""
    current: dict[int, Answer] = {}
    stack: list[int] = []
    for e in events:
        kind = e.get("type")
        if kind == "answer":
            q = int(e["query"])
            if q in current:
                stack.remove(q)
            current[q] = Answer(q, str(e["answer"]), str(e.get("time", "")))
            stack.append(q)
        elif kind == "undo":
            if not stack:
                raise PrefDataError(f"{path}: an undo with nothing to undo; the answer log is damaged")
            del current[stack.pop()]
        elif kind != "header":
            raise PrefDataError(f"{path}: unknown event type {kind!r}")
    return current, stack


def read_log(path: str | os.PathLike) -> tuple[dict, dict[int, Answer], list[int]]:
    """Read an annotator's log without locking it: (header, {query: Answer}, answering order)."""
    path = Path(path)
    events, _ = _read_lines(path)
    if not events or events[0].get("type") != "header":
        raise PrefDataError(f"{path}: not an answer log (no header line)")
    current, stack = replay(events, path)
    return events[0], current, stack


def annotator_logs(directory: str | os.PathLike) -> dict[str, Path]:
    """{annotator name: log path} of the answer logs in an annotation folder, sorted by name."""
    directory = Path(directory)
    if not directory.is_dir():
        return {}
    return {p.name[: -len(LOG_SUFFIX)]: p for p in sorted(directory.glob("*" + LOG_SUFFIX))}


class AnswerLog:
    """One annotator's answers to a dataset's queries, held open (and locked) by one server.

    ``n_queries`` bounds the query ids; ``fingerprint`` must match the log's header, so that answers
    given to other queries (a dataset regenerated under the same name) are never mixed in.
    """

    def __init__(self, path: str | os.PathLike, annotator: str, n_queries: int, fingerprint: str,
                 dataset: str = ""):
        self.path = Path(path)
        self.annotator = check_annotator_name(annotator)
        self.n_queries = int(n_queries)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise PrefDataError(f"cannot write answers to {self.path}: {e.strerror or e} (the answers live "
                                "beside the dataset; copy it to a folder you can write to)") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise PrefDataError(f"annotator {annotator!r} is already labelling this dataset in another server "
                                f"({self.path} is locked); use another --annotator name or stop the other server") from None
        self._file = os.fdopen(fd, "r+b")
        try:
            events, end = _read_lines(self.path)
            if end < self.path.stat().st_size:
                # A crash mid-write left a torn last line: cut it so the next line starts clean.
                self._file.truncate(end)
            if not events:
                self._append({"type": "header", "annotator": annotator, "dataset": dataset,
                              "fingerprint": fingerprint, "n_queries": self.n_queries, "created": _now()})
                fsync_path(self.path.parent)
            elif events[0].get("type") != "header":
                raise PrefDataError(f"{self.path}: not an answer log (no header line)")
            elif events[0].get("fingerprint") != fingerprint:
                raise PrefDataError(f"{self.path} holds answers to other queries than this dataset's (was the "
                                    "dataset regenerated under the same name?); move the log away to start afresh")
            self.current, self.order = replay(events, self.path)
        except BaseException:
            self._file.close()
            raise

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __enter__(self) -> AnswerLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _append(self, event: dict) -> None:
        """Append one event line, on disk before returning. A write the file system refuses (a full
        disk) is cut back to the last whole line, so the next answer never follows a torn one, and
        is one PrefDataError (the page shows it; the answer is not recorded)."""
        fd = self._file.fileno()  # unbuffered writes: a failed one leaves nothing queued to follow later
        end = os.lseek(fd, 0, os.SEEK_END)
        data = (json.dumps(event, sort_keys=True) + "\n").encode()
        try:
            written = 0
            while written < len(data):
                written += os.write(fd, data[written:])
            os.fsync(fd)
        except OSError as e:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, end)
            raise PrefDataError(f"{self.path}: the answer could not be saved ({e.strerror or e}); free some room "
                                "and answer again") from None

    def answer(self, query: int, answer: str, seg: tuple[int, int], swapped: bool = False) -> Answer:
        """Record an answer (written to disk before returning). ``answer`` speaks of the segments
        ('left' = the first); ``swapped`` records that the page showed them the other way round."""
        if answer not in ANSWERS:
            raise PrefDataError(f"answer must be one of {', '.join(ANSWERS)}, got {answer!r}")
        if not 0 <= query < self.n_queries:
            raise PrefDataError(f"query {query} does not exist (the dataset has {self.n_queries})")
        now = _now()
        event: dict[str, object] = {"type": "answer", "query": int(query), "seg": [int(seg[0]), int(seg[1])],
                                    "answer": answer, "annotator": self.annotator, "time": now}
        if swapped:
            event["shown_swapped"] = True
        self._append(event)
        if query in self.current:
            self.order.remove(query)
        self.current[query] = Answer(int(query), answer, now)
        self.order.append(int(query))
        return self.current[query]

    def undo(self) -> Answer:
        """Retract the most recent answer; returns it."""
        if not self.order:
            raise PrefDataError("nothing to undo")
        query = self.order[-1]
        self._append({"type": "undo", "query": query, "annotator": self.annotator, "time": _now()})
        self.order.pop()
        return self.current.pop(query)

