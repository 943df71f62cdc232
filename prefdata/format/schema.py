"""The format's name and version, its episode stores, and how root attributes are stored: containers
and None as JSON text (HDF5 attributes hold only scalars, strings and arrays), read back by
``decode_attr``."""

from __future__ import annotations

import json

import numpy as np

SCHEMA_VERSION = 1
FORMAT_NAME = "prefdata"
# The episode stores, each with the words a message names it by.
PARTS = {"pool": "the pool", "heldout": "the held-out episodes"}


def encode_attr(value):
    """A root attribute as HDF5 stores it: dicts, lists and tuples as sorted JSON, None as "null"."""
    if isinstance(value, (dict, list, tuple)):
        return json.dumps(value, sort_keys=True)
    if value is None:
        return "null"
    return value


def decode_attr(value):
    """A root attribute as written: JSON text back to its container, numpy scalars to Python ones;
    text that only looks like JSON stays text."""
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, str) and value[:1] in ("{", "[") or value == "null":
        try:
            return json.loads(value)
        except json.JSONDecodeError:
            return value
    if isinstance(value, np.generic):
        return value.item()
    return value
