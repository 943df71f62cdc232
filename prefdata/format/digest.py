"""A checksum of every array of a dataset, stored at write time and checked on request.

A flipped byte inside an array is invisible to HDF5 (our files store no checksum of their data, as
Minari and D4RL publish one per dataset): ``write_dataset`` stores ``array_sha256``, a root attribute
holding, per array, the sha256 of its name, dtype, shape and bytes, and ``prefdata validate`` reads
every array again and compares (reading a dataset with ``load`` checks nothing, so it stays fast).
Files written before the attribute existed stay readable and are reported as unchecked.
"""

from __future__ import annotations

import hashlib
import json

import h5py
import numpy as np

ATTR = "array_sha256"
"""The root attribute: JSON {array path: hex sha256}."""


def array_digest(name: str, data: np.ndarray) -> str:
    """sha256 of an array's path, dtype, shape and bytes (strings by their list's repr)."""
    h = hashlib.sha256(name.encode())
    h.update(f"{data.dtype}{data.shape}".encode())
    h.update(np.ascontiguousarray(data).tobytes() if data.dtype != object else repr(data.tolist()).encode())
    return h.hexdigest()


def array_digests(f: h5py.File) -> dict[str, str]:
    """{path: digest} of every array in the file, read back as a reader sees it."""
    out: dict[str, str] = {}

    def visit(name: str, obj) -> None:
        if isinstance(obj, h5py.Dataset):
            out[name] = array_digest(name, obj[()])

    f.visititems(visit)
    return dict(sorted(out.items()))


def store(f: h5py.File) -> None:
    """Write the attribute for the arrays the file holds now (the last thing written)."""
    f.attrs[ATTR] = json.dumps(array_digests(f), sort_keys=True)


def problems(f: h5py.File, warning: str) -> list[str]:
    """The arrays whose bytes differ from those written, arrays added or missing since; a warning
    (starting with ``warning``) when the file has no stored checksum."""
    if ATTR not in f.attrs:
        return [f"{warning}no stored checksum of the arrays (a file written before prefdata stored one): "
                "their bytes are unchecked"]
    raw = f.attrs[ATTR]
    try:
        recorded = json.loads(raw.decode() if isinstance(raw, bytes) else raw)
        if not isinstance(recorded, dict) or not all(isinstance(v, str) for v in recorded.values()):
            raise ValueError
    except (ValueError, TypeError, AttributeError):
        return [f"attribute {ATTR!r} is damaged: not the JSON table of array checksums it was written as"]
    found = array_digests(f)
    out = [f"array {name}: its bytes differ from those written (checksum mismatch)"
           for name in found if name in recorded and found[name] != recorded[name]]
    out += [f"array {name}: written with the file but missing" for name in recorded if name not in found]
    out += [f"array {name}: not in the file's checksum table (added after it was written)"
            for name in found if name not in recorded]
    return out
