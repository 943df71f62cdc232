"""prefdata: offline, reproducible preference datasets for preference-based RL.

Python API: ``prefdata.load(path)`` opens a dataset (``len(ds)``, ``ds.attrs``, ``ds.pair_arrays(idx)``,
``ds.heldout_episodes()``); ``prefdata.teachers`` holds the B-Pref teachers; ``prefdata.synthetic``
the simulator-free test environment; ``prefdata.generate`` the pipeline from episodes to a file.
"""

__version__ = "0.1.0"

from prefdata.common.errors import PrefDataError  # noqa: E402
from prefdata.format import PreferenceDataset  # noqa: E402
from prefdata.importers import load  # noqa: E402  (ours directly, other projects' files converted)

__all__ = ["PrefDataError", "PreferenceDataset", "load", "__version__"]
