"""reward_learning: reward-model ensembles trained on preference datasets, with or without MCP mixup.

``train(dataset_path, TrainConfig(...), out_dir)`` writes a run folder (reward_learning.run);
``load(run_dir)`` returns a ``RewardModel`` with ``predict``, ``predict_members``,
``preference_prob`` and ``preference_prob_members``; ``parse_mixup`` reads a ``--mixup`` spec.

The six names are imported on first use, so that ``reward-train --help``, and its refusals of a bad
file or folder, come without importing PyTorch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from prefdata.common.lazy import lazy_names

if TYPE_CHECKING:
    from reward_learning.config import TrainConfig
    from reward_learning.mixup import MixupSpec, parse_mixup
    from reward_learning.model import RewardModel
    from reward_learning.run import load
    from reward_learning.trainer import train

__all__ = ["MixupSpec", "RewardModel", "TrainConfig", "load", "parse_mixup", "train"]
_HOME = {"MixupSpec": "reward_learning.mixup", "RewardModel": "reward_learning.model", "TrainConfig": "reward_learning.config",
         "load": "reward_learning.run", "parse_mixup": "reward_learning.mixup", "train": "reward_learning.trainer"}

__getattr__ = lazy_names(__name__, _HOME)
