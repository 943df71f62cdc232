"""What a path is, before anything is opened, written or replaced.

The rules every reader and writer of the project shares:

- a file the user names (a dataset, a results log, a grid) may be reached through a link, but what
  it names must be a regular file: a FIFO would block the first ``open`` for ever, a device would be
  read without end;
- a file inside a folder the project made (a run folder) is opened without following a link
  (``O_NOFOLLOW``) and must be a regular file of that folder, so a planted link never leads a
  command outside it;
- an output is written only onto an absent path or a regular file, never onto a link, a FIFO, a
  device or a socket, and never under a name the file system cannot hold.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from prefdata.common.errors import PrefDataError

_KINDS = ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"),
          (stat.S_ISREG, "a regular file"))


def kind(mode: int) -> str:
    """What an ``st_mode`` is, in words ('a FIFO (named pipe)', 'a symbolic link', ...)."""
    for test, name in _KINDS:
        if test(mode):
            return name
    return "a special file"


def lstat(path: str | os.PathLike) -> os.stat_result | None:
    """The path's own status (a link is not followed), None when nothing is there."""
    try:
        return os.lstat(path)
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        return None


def check_regular_file(path: str | os.PathLike, what: str = "") -> Path:
    """``path`` names (possibly through a link) a regular file; else one PrefDataError naming it.
    Nothing is opened, so a FIFO or a device is refused without blocking."""
    path = Path(path)
    label = f"{what} {path}" if what else str(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise PrefDataError(f"{label}: no such file") from None
    except OSError as e:
        raise PrefDataError(f"{label}: cannot be read ({e.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise PrefDataError(f"{label} is a directory, expected a file")
    if not stat.S_ISREG(st.st_mode):
        raise PrefDataError(f"{label} is {kind(st.st_mode)}, not a regular file")
    return path


def link_or_special(path: str | os.PathLike, folders: bool = True) -> str | None:
    """What is wrong with an entry inside a folder the project made: 'a symbolic link to X',
    'a FIFO (named pipe)', ...; None for a regular file, an absent path or (with ``folders``) a
    real folder."""
    st = lstat(path)
    if st is None or stat.S_ISREG(st.st_mode) or (folders and stat.S_ISDIR(st.st_mode)):
        return None
    if stat.S_ISLNK(st.st_mode):
        try:
            return f"a symbolic link to {os.readlink(os.fspath(path))}"
        except OSError:
            return "a symbolic link"
    return kind(st.st_mode)


def open_inside(path: str | os.PathLike, flags: int = os.O_RDONLY, mode: int = 0o666) -> int:
    """``os.open`` of a file inside a project folder without following a link and without blocking
    on a FIFO; a PrefDataError naming the file when it is a link or not a regular file."""
    problem = link_or_special(path, folders=False)
    if problem is not None:
        raise PrefDataError(f"{path} is {problem}; a run folder's files must be its own regular files")
    nofollow = getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(path, flags | nofollow | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0), mode)
    except OSError as e:
        if e.errno in (errno.ELOOP, errno.ENXIO):  # replaced by a link or a FIFO since the check
            raise PrefDataError(f"{path} is {link_or_special(path) or 'not a regular file'}; a run folder's "
                                "files must be its own regular files") from None
        raise
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise PrefDataError(f"{path} is {kind(st.st_mode)}, not a regular file")
    os.set_blocking(fd, True)
    return fd


def read_inside(path: str | os.PathLike, limit: int | None = None) -> bytes:
    """The bytes of a regular file inside a project folder (no link followed, no FIFO waited on);
    with ``limit``, a file larger than that many bytes is refused before it is read."""
    fd = open_inside(path)
    try:
        size = os.fstat(fd).st_size
        if limit is not None and size > limit:
            raise PrefDataError(f"{path} holds {size} bytes, more than the {limit} such a file can hold")
        with os.fdopen(fd, "rb", closefd=False) as f:
            return f.read()
    finally:
        os.close(fd)


def append_inside(path: str | os.PathLike, text: str, truncate: bool = False, sync: bool = False) -> None:
    """Append ``text`` to (or with ``truncate``, replace the content of) a regular file inside a
    project folder, creating it if absent; a link or a FIFO there is refused, never written through."""
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if truncate else os.O_APPEND)
    fd = open_inside(path, flags)
    try:
        with os.fdopen(fd, "w", closefd=False) as f:
            f.write(text)
            f.flush()
            if sync:
                os.fsync(fd)
    finally:
        os.close(fd)


def _name_max(folder: Path) -> int:
    while not folder.exists():
        folder = folder.parent
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def check_name_lengths(path: str | os.PathLike, option: str = "--out") -> None:
    """Every part of ``path`` fits the file system's limit on a name (255 bytes on most)."""
    path = Path(path)
    limit = _name_max(path.parent if str(path.parent) else Path("."))
    for part in path.parts:
        size = len(os.fsencode(part))
        if size > limit:
            raise PrefDataError(f"{option}: the name {part[:24]}... has {size} bytes; this file system allows "
                                f"{limit} in one name")


def check_replaceable(path: str | os.PathLike, option: str = "--out") -> None:
    """An output may be written at ``path``: nothing is there, or a regular file (whether it may be
    replaced is the caller's question). A link, a FIFO, a device or a socket is refused, whatever
    ``--force`` says: replacing a link or a device node is never what was meant."""
    st = lstat(path)
    if st is None or stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode):
        return
    what = link_or_special(path) or kind(st.st_mode)
    raise PrefDataError(f"{option} {path} is {what}; only a regular file or a new path is written "
                        "(give another path)")
