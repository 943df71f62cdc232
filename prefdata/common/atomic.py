"""Atomic output files: write to a temporary file beside the target, fsync, rename on success.

A failed or interrupted write leaves no partial file at the target, and an existing target is only
replaced with ``force=True``, and only when it is a regular file: a link, a FIFO, a device or a
socket at the target is refused, never replaced. Without ``force`` the file is put in place by an
exclusive create (a hard link of the finished temporary), so of two processes writing one new
output at once the second is refused with one line instead of replacing the first's file.

The file gets the permissions any new file would get (0666 less the umask), not ``mkstemp``'s
0600. Temporaries are named ``.NAME.PID.*.tmp``; one whose process is gone (killed mid-write) is
removed by the next write of the same target, while those of live processes (parallel sweep workers
building one file) are left alone.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from prefdata.common.errors import NO_ROOM, OutOfSpace, PrefDataError
from prefdata.common.paths import check_replaceable


def check_writable(path: str | os.PathLike, force: bool) -> Path:
    """Fail early, before any work, when ``path`` exists and ``force`` is not set."""
    path = Path(path)
    check_replaceable(path, option="output")
    if path.exists() and not force:
        raise PrefDataError(f"{path} already exists; pass --force to overwrite it")
    if path.exists() and path.is_dir():
        raise PrefDataError(f"{path} is a directory, expected a file path")
    return path


def temporaries(path: Path) -> list[Path]:
    """The temporary files of ``path`` that ``atomic_path`` makes (``.NAME.*.tmp`` beside it)."""
    return sorted(path.parent.glob(f".{path.name}.*.tmp")) if path.parent.is_dir() else []


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def stale_temporaries(path: Path) -> list[Path]:
    """Temporaries of ``path`` whose writing process no longer runs (or that carry no process id)."""
    stale = []
    for tmp in temporaries(path):
        pid = tmp.name[len(path.name) + 2:].split(".", 1)[0]
        if not pid.isdigit() or not _alive(int(pid)):
            stale.append(tmp)
    return stale


def _umask() -> int:
    # os.umask can only be read by setting it; it is set straight back.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def fsync_path(path: Path) -> None:
    """Flush a file's (or a folder's entries') data to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _create_exclusively(tmp: Path, path: Path) -> None:
    """Put the finished ``tmp`` at ``path`` only if nothing is there yet: a hard link fails when the
    name exists, atomically, so a second writer of one new output is refused, never a silent
    overwrite. File systems without hard links claim the name with an exclusive create instead."""
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise PrefDataError(f"{path} was created by another process while this one ran; it was left as it is "
                            "and nothing was written (pass --force to overwrite it)") from None
    except OSError:
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
        except FileExistsError:
            raise PrefDataError(f"{path} was created by another process while this one ran; it was left as it "
                                "is and nothing was written (pass --force to overwrite it)") from None
        os.replace(tmp, path)
        return
    tmp.unlink()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; once the block succeeds, give it the usual
    permissions, fsync it and rename it onto ``path`` (then fsync the folder, so the rename lasts).

    The temporary file is removed if the block raises (including KeyboardInterrupt).
    """
    path = check_writable(path, force)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise PrefDataError(f"cannot write {path}: its folder {path.parent} cannot be created ({e.strerror})") from None
    for stale in stale_temporaries(path):
        stale.unlink(missing_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if tmp_path.is_file():
            os.chmod(tmp_path, 0o666 & ~_umask())
            fsync_path(tmp_path)
        check_replaceable(path, option="output")  # what may have appeared there while the work ran
        if force or not tmp_path.is_file():
            os.replace(tmp_path, path)
        else:
            _create_exclusively(tmp_path, path)
        fsync_path(path.parent)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def write_bytes(path: Path, data: bytes, what: str = "file") -> None:
    """Write ``data`` to ``path`` (created or truncated) with plain writes; a write refused for lack
    of room (a full disk, a quota, a file-size limit) is ``OutOfSpace`` naming the folder and the
    size. With ``atomic_path`` around it, the temporary is then removed and the target untouched."""
    try:
        with open(path, "wb") as out:
            view = memoryview(data)
            while view:
                view = view[out.write(view):]
    except OSError as e:
        if e.errno in NO_ROOM:
            raise OutOfSpace(f"{path.parent}: no room to write the {len(data) / 2**20:.1f} MB {what} ({e.strerror}); "
                             "nothing was written") from None
        raise



def replace_text(path: str | os.PathLike, text: str, what: str = "file") -> Path:
    """Replace ``path`` with ``text`` atomically (a temporary, then a rename): a full disk leaves the
    old file and no half-written one (``OutOfSpace``, one line)."""
    with atomic_path(path, force=True) as tmp:
        write_bytes(tmp, text.encode(), what)
    return Path(path)
