"""``--method sce,alpha=A,beta=B``: symmetric cross-entropy (Wang et al., ICCV 2019):
alpha * CE(y, p) + beta * RCE, the reverse cross-entropy RCE = -sum_k p_k log y_k with log 0 taken
as A = -4 (the paper's clipping), so a confidently contradicted label costs at most 4 beta."""

from __future__ import annotations

import torch

from prefdata.common.errors import PrefDataError
from reward_learning.losses import pair_cross_entropy
from reward_learning.methods.base import Method

LOG_ZERO = -4.0
"""The paper's A: log 0 in the reverse cross-entropy."""


class Sce(Method):
    name = "sce"
    keys = ("alpha", "beta")

    def __init__(self, options: dict[str, str], spec: str):
        super().__init__(options, spec)
        # the paper's CIFAR-10 setting (alpha 0.1, beta 1): its closest to a two-outcome problem
        self.alpha = self.option("alpha", "0.1", low=0.0)
        self.beta = self.option("beta", "1.0", low=0.0)
        if self.alpha == 0 and self.beta == 0:
            raise PrefDataError(f"method sce: alpha and beta are both 0 in {spec!r}, so the loss is zero and nothing "
                                "would be trained; give either a positive weight")

    def settings(self) -> dict:
        return {"alpha": self.alpha, "beta": self.beta, "log_zero": LOG_ZERO}

    def pair_loss(self, logits: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        p = torch.softmax(logits, dim=-1)
        reverse = -(p * torch.log(y).clamp_min(LOG_ZERO)).sum(-1)
        return self.alpha * pair_cross_entropy(logits, y) + self.beta * reverse
