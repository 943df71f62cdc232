"""prefdata: offline, reproducible preference datasets for preference-based RL.

Python API: ``prefdata.load(path)`` opens a dataset (``len(ds)``, ``ds.attrs``, ``ds.pair_arrays(idx)``,
``ds.heldout_episodes()``); ``prefdata.teachers`` holds the B-Pref teachers; ``prefdata.synthetic``
the simulator-free test environment; ``prefdata.generate`` the pipeline from episodes to a file.
"""

from prefdata.common.errors import PrefDataError
from prefdata.common.version import __version__
from prefdata.format import PreferenceDataset
from prefdata.importers import load  # ours directly, other projects' files converted

__all__ = ["PrefDataError", "PreferenceDataset", "load", "__version__"]
