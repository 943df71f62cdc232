"""Can an output be written? Checked when a command starts, before any of its work, so that a
typo in ``--out`` costs a second, not an hour of generation followed by an OSError."""

from __future__ import annotations

import os
from pathlib import Path

from prefdata.common.errors import PrefDataError
from prefdata.common.paths import check_name_lengths, check_replaceable, kind, lstat


def _check_creatable(path: Path) -> None:
    """The nearest existing folder above ``path`` is a folder this process may write in (missing
    folders between it and ``path`` are created by the writers)."""
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise PrefDataError(f"cannot write {path}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise PrefDataError(f"cannot write {path}: no permission to write in the folder {parent}")
    if parent != path.parent:  # folders to create: try one (and take it away) where they would go
        import tempfile

        try:
            os.rmdir(tempfile.mkdtemp(prefix=".prefdata-probe-", dir=parent))
        except OSError as e:
            raise PrefDataError(f"cannot write {path}: a folder cannot be created in {parent} ({e.strerror})") from None


def check_output_file(path: str | os.PathLike, force: bool, option: str = "--out") -> Path:
    """``path`` can be written as a new file: not a folder, not an existing file unless ``force``."""
    if not str(path):
        raise PrefDataError(f"{option}: empty path")
    if str(path).endswith(("/", os.sep)):
        raise PrefDataError(f"{option} {path} ends with '/', which names a folder; give a file path such as "
                            f"{Path(path) / 'out.h5'}")
    path = Path(path)
    check_name_lengths(path, option)
    check_replaceable(path, option)
    if path.is_dir():
        raise PrefDataError(f"{option} {path} is a directory; give a file path such as {path / 'out.h5'}")
    if path.exists() and not force:
        raise PrefDataError(f"{path} already exists; pass --force to overwrite it")
    if path.exists() and not os.access(path, os.W_OK):
        raise PrefDataError(f"cannot overwrite {path}: no permission to write it")
    _check_creatable(path)
    return path


def check_output_folder(path: str | os.PathLike, option: str = "--out") -> Path:
    """``path`` can be a folder: an existing folder or one that can be created, never a file. What an
    existing folder may hold is the writer's own question (resume, --force, its run marker)."""
    if not str(path):
        raise PrefDataError(f"{option}: empty path")
    path = Path(path)
    check_name_lengths(path, option)
    st = lstat(path)
    if st is not None and path.exists() and not path.is_dir():
        what = "a file" if path.is_file() else kind(os.stat(path).st_mode)
        raise PrefDataError(f"{option} {path} is {what}; it needs a folder")
    if st is not None and not path.exists():
        raise PrefDataError(f"{option} {path} is a symbolic link to {os.readlink(path)}, which does not exist; "
                            "it needs a folder")
    if path.is_dir():
        if not os.access(path, os.W_OK | os.X_OK):
            raise PrefDataError(f"cannot write in {path}: no permission")
    else:
        _check_creatable(path)
    return path
