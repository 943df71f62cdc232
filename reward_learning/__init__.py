"""reward_learning: reward-model ensembles trained on preference datasets, with or without MCP mixup.

``train(dataset_path, TrainConfig(...), out_dir)`` writes a run folder (reward_learning.run);
``load(run_dir)`` returns a ``RewardModel`` with ``predict``, ``predict_members``,
``preference_prob`` and ``preference_prob_members``; ``parse_mixup`` reads a ``--mixup`` spec.
"""

from reward_learning.config import TrainConfig
from reward_learning.mixup import MixupSpec, parse_mixup
from reward_learning.model import RewardModel
from reward_learning.run import load
from reward_learning.trainer import train

__all__ = ["MixupSpec", "RewardModel", "TrainConfig", "load", "parse_mixup", "train"]
