"""prefdata: offline, reproducible preference datasets for preference-based RL.

Python API: ``prefdata.load(path)`` opens a dataset (``len(ds)``, ``ds.attrs``, ``ds.pair_arrays(idx)``,
``ds.heldout_episodes()``); ``prefdata.teachers`` holds the B-Pref teachers; ``prefdata.synthetic``
the simulator-free test environment; ``prefdata.generate`` the pipeline from episodes to a file.
"""

import os
from typing import TYPE_CHECKING

from prefdata.common.errors import PrefDataError
from prefdata.common.version import __version__
from prefdata.format import PreferenceDataset

if TYPE_CHECKING:
    from prefdata.importers.interface import ImportConfig


def load(path: str | os.PathLike, config: "ImportConfig | None" = None) -> PreferenceDataset:
    """Open a dataset: ours directly, other projects' files converted (``prefdata.importers.load``).
    The importers are imported on the first call, so that importing any prefdata module does not
    load all eight of them."""
    from prefdata.importers import load as load_any

    return load_any(path, config)

__all__ = ["PrefDataError", "PreferenceDataset", "load", "__version__"]
