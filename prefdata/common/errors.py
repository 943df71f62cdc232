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
