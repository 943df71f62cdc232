"""The one exception type for errors a user can cause.

The CLI prints its message without a traceback and exits non-zero; library callers can catch it.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path


class PrefDataError(Exception):
    """A problem with the user's input: a path, a parameter, a file's contents. The message says
    what was wrong and, where it helps, what to do."""

    exit_code = 2
    """What a command exits with (2: bad input)."""


class OutOfSpace(PrefDataError):
    """A write that the file system refused for lack of room (a full disk, a quota, a file-size
    limit): not the input's fault, so a command exits 1. Nothing half-written is left."""

    exit_code = 1


NO_ROOM = (28, 27, 122)
"""errno values of a write refused for lack of room: ENOSPC, EFBIG, EDQUOT (Linux)."""


@contextlib.contextmanager
def naming(path: str | os.PathLike) -> Iterator[None]:
    """Errors about a file's contents raised inside name the file first (those that already do are
    left as they are)."""
    try:
        yield
    except PrefDataError as e:
        if str(e).startswith((os.fspath(path), str(Path(path)))):  # ./x.h5 is named x.h5 by its reader
            raise
        raise PrefDataError(f"{path}: {e}") from None
