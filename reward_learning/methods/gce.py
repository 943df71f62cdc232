"""``--method gce,q=Q``: generalised cross-entropy (Zhang & Sabuncu, NeurIPS 2018) on the
Bradley-Terry probability: per pair sum_k y_k (1 - p_k^q) / q. q -> 0 is the cross-entropy, q = 1
the mean absolute error 1 - p_y, which is robust to label noise but slow to fit."""

from __future__ import annotations

import torch

from reward_learning.methods.base import Method


class Gce(Method):
    name = "gce"
    keys = ("q",)

    def __init__(self, options: dict[str, str], spec: str):
        super().__init__(options, spec)
        self.q = self.option("q", "0.7", low=0.0, high=1.0, low_open=True)  # the paper's q

    def settings(self) -> dict:
        return {"q": self.q}

    def pair_loss(self, logits: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        # p^q as exp(q log p): stays finite where p underflows to 0
        p_q = torch.exp(self.q * torch.log_softmax(logits, dim=-1))
        return (y * (1 - p_q)).sum(-1) / self.q
