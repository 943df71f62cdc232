"""Atomic output files: write to a temporary file beside the target, rename on success.

A failed or interrupted write leaves no partial file, and an existing target is only replaced
with ``force=True``.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator

from prefdata.common.errors import PrefDataError


def check_writable(path: str | os.PathLike, force: bool) -> Path:
    """Fail early, before any work, when ``path`` exists and ``force`` is not set."""
    path = Path(path)
    if path.exists() and not force:
        raise PrefDataError(f"{path} already exists; pass --force to overwrite it")
    if path.exists() and path.is_dir():
        raise PrefDataError(f"{path} is a directory, expected a file path")
    return path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it onto ``path`` if the block succeeds.

    The temporary file is removed if the block raises (including KeyboardInterrupt).
    """
    path = check_writable(path, force)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise
