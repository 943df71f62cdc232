"""``disagree``: PEBBLE whose per-pair loss is down-weighted where the reward ensemble disagrees.

At the start of every epoch the ensemble's members give each training pair a probability that its
second segment is better; their standard deviation ``s`` (0 where they agree) sets the pair's weight
``exp(-k * s)`` for the epoch (``k``: ``disagree,k=5``), the weights of a batch rescaled to mean 1 so
the loss keeps its scale. A corrupted label tends to be one the members disagree on once some of
them have fitted it, so it counts less.

It is written against the same narrow interface as the learners inside prefdata: a subclass of
``reward_learning.methods.base.Method`` overriding hooks, reading the run only through the
``TrainingView`` handed to ``bind``.
"""

from __future__ import annotations

import torch

from reward_learning.methods.base import MemberReward, Method


class Disagree(Method):
    name = "disagree"
    keys = ("k",)

    def __init__(self, options: dict[str, str], spec: str):
        super().__init__(options, spec)
        self.k = self.option("k", "5", float, low=0.0)
        self._weight: torch.Tensor | None = None

    def settings(self) -> dict:
        return {"k": self.k}

    def start_epoch(self, epoch: int, state: dict) -> None:
        p_second = torch.softmax(self.view.train_logits(), dim=-1)[..., 1]  # (M, N)
        spread = p_second.std(dim=0, unbiased=False) if p_second.shape[0] > 1 else torch.zeros_like(p_second[0])
        self._weight = torch.exp(-self.k * spread)

    def weights(self, idx: torch.Tensor, x: torch.Tensor, y: torch.Tensor, peer: MemberReward) -> torch.Tensor | None:
        assert self._weight is not None  # start_epoch runs before an epoch's first step
        w = self._weight[idx]
        return w / w.mean(dim=-1, keepdim=True).clamp_min(1e-12)
