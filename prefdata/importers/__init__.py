"""Datasets of other projects: import into our format, export out of it, and ``load`` any of them.

One ``Storage`` per format (see ``interface.py``): d4rl, minari, pt, uni-rlhf, ipl, imitation, each a
plug-in of the group ``prefdata.importers`` (``prefdata.common.plugins``): a package installed beside
this one adds a format with an entry point naming its ``Storage`` subclass, nothing here changed.
``load(path)`` opens our HDF5 files directly; an IPL npz, an imitation pickle, a Minari dataset
(id or folder) or a D4RL file is converted on the fly into a temporary file of our format that
is deleted when the dataset is closed. Formats and conventions: docs/importers.md.
"""

from __future__ import annotations

import os
import tempfile
import weakref
from collections.abc import Sequence
from pathlib import Path

import h5py

from prefdata.common.errors import PrefDataError
from prefdata.common.paths import check_regular_file
from prefdata.common.plugins import Registry
from prefdata.format import FORMAT_NAME, PreferenceDataset
from prefdata.format.read import damaged_hdf5, from_hdf5
from prefdata.importers.interface import ImportConfig, Imported, Storage
from prefdata.importers.minari_storage import locate, minari_root


def _check(name: str, obj: object) -> None:
    if not (isinstance(obj, type) and issubclass(obj, Storage)):
        raise PrefDataError(f"dataset importer {name!r} is {obj!r}, not a subclass of prefdata.importers.interface.Storage")
    if getattr(obj, "name", None) != name:
        raise PrefDataError(f"dataset importer {name!r}: its class {obj.__qualname__} is named "
                            f"{getattr(obj, 'name', None)!r}; the entry point's name and the class's must agree")


FORMATS: Registry[type[Storage]] = Registry("prefdata.importers", "d4rl", _check)
"""Every installed format by name."""
EXPORT_FORMATS = ("ipl", "minari")
# Order matters: a Minari main_data.hdf5 is also HDF5, and only IPL files are zip archives. Formats
# from plug-ins are asked after these, in name order.
_DETECT_ORDER = ("minari", "ipl", "imitation", "d4rl")


def storage(fmt: str) -> Storage:
    if fmt not in FORMATS:
        raise PrefDataError(f"unknown format {fmt!r}; known: {', '.join(FORMATS.names())}")
    return FORMATS[fmt]()


def _check_sources(sources: Sequence[str]) -> None:
    """A source that exists and is no folder must be a regular file: a FIFO or a device would block
    or never end the first read."""
    for source in sources:
        if os.path.lexists(source) and not os.path.isdir(source):
            check_regular_file(source)


def read(fmt: str, sources: Sequence[str], config: ImportConfig | None = None) -> Imported:
    """Read ``sources`` of format ``fmt`` into our terms (nothing is written)."""
    _check_sources([str(s) for s in sources])
    with damaged_hdf5(", ".join(str(s) for s in sources)):
        return storage(fmt).read([str(s) for s in sources], config or ImportConfig())


def import_dataset(fmt: str, sources: Sequence[str], out: str | os.PathLike, config: ImportConfig | None = None,
                   force: bool = False) -> Path:
    """Read ``sources`` and write them atomically to ``out`` in our format."""
    from prefdata.common.atomic import check_writable

    check_writable(out, force)
    return read(fmt, sources, config).write(out, force=force)


def export_dataset(path: str | os.PathLike, fmt: str, out: str, force: bool = False, progress: bool = False) -> str:
    """Write a dataset of ours as ``fmt`` (ipl: an npz path; minari: a dataset id)."""
    if fmt not in EXPORT_FORMATS:
        raise PrefDataError(f"cannot export to {fmt!r}; export formats: {', '.join(EXPORT_FORMATS)}")
    with PreferenceDataset(path) as ds:
        return storage(fmt).write(ds, out, force=force, progress=progress)


def _is_ours(path: Path) -> bool:
    try:
        with h5py.File(path, "r") as f:
            value = f.attrs.get("format")
    except Exception as e:  # not HDF5, or HDF5 too damaged to say: the readers say what is wrong
        if isinstance(e, OSError) or from_hdf5(e):
            return False
        raise
    return (value.decode() if isinstance(value, bytes) else value) == FORMAT_NAME


def _first_byte(path: Path) -> bytes:
    with open(path, "rb") as f:
        return f.read(1)


def detect(path: str | os.PathLike) -> str:
    """'prefdata' or the name of the foreign format of a file, folder or Minari id. Files that no
    foreign format claims count as 'prefdata', so PreferenceDataset reports what is wrong with them."""
    _check_sources([str(path)])
    p = Path(path)
    if p.is_file() and h5py.is_hdf5(p) and _is_ours(p):
        return "prefdata"
    if not p.exists():
        try:
            locate(str(path))
            return "minari"
        except PrefDataError:
            raise PrefDataError(f"{path}: no such file, folder or Minari dataset id (under {minari_root()})") from None
    for name in (*_DETECT_ORDER, *(n for n in FORMATS.names() if n not in _DETECT_ORDER)):
        with damaged_hdf5(path):
            if FORMATS[name].detect(p):
                return name
    if p.is_file() and _first_byte(p) == b"\x80":
        raise PrefDataError(f"{path}: a pickle that prefdata.load does not open alone; PT and Uni-RLHF label "
                            "files need their D4RL dataset: use `prefdata import pt|uni-rlhf LABELS... "
                            "DATASET.hdf5 --out FILE`")
    return "prefdata"


class TemporaryDataset(PreferenceDataset):
    """A foreign dataset converted into a temporary file of our format, deleted on ``close``.
    ``source`` is what was loaded and ``source_format`` its format."""

    def __init__(self, tmp: Path, source: str, source_format: str):
        super().__init__(tmp)
        self.source = source
        self.source_format = source_format
        self._cleanup = weakref.finalize(self, _remove, self._file, tmp)

    def close(self) -> None:
        self._cleanup()

    def __repr__(self) -> str:
        return f"{super().__repr__()[:-1]}, source={self.source!r}, format={self.source_format!r})"


def _remove(file: h5py.File, path: Path) -> None:
    if file.id.valid:
        file.close()
    path.unlink(missing_ok=True)


def load(path: str | os.PathLike, config: ImportConfig | None = None) -> PreferenceDataset:
    """Open a dataset: ours directly, a foreign one (IPL npz, imitation pickle, Minari id or folder,
    D4RL hdf5) converted on the fly. Either way the result has the PreferenceDataset API."""
    fmt = detect(path)
    if fmt == "prefdata":
        return PreferenceDataset(path)
    imported = read(fmt, [str(path)], config)
    fd, tmp = tempfile.mkstemp(prefix="prefdata-load-", suffix=".h5")
    os.close(fd)
    try:
        imported.write(tmp, force=True)
        return TemporaryDataset(Path(tmp), str(path), fmt)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


__all__ = ["FORMATS", "EXPORT_FORMATS", "ImportConfig", "Imported", "Storage", "TemporaryDataset", "detect",
           "export_dataset", "import_dataset", "load", "read", "storage"]
