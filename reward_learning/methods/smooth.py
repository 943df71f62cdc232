"""``--method smooth,alpha=A``: label smoothing, the targets (1 - A, A) for a hard label (B-Pref's
``label_margin``). The key control for MCP: mixup at beta 8 is close to smoothing towards 0.5."""

from __future__ import annotations

import torch

from reward_learning.methods.base import Method


class Smooth(Method):
    """Targets y' = (1 - 2A) y + A: (1, 0) becomes (1 - A, A); an equal label (0.5, 0.5) stays."""

    name = "smooth"
    keys = ("alpha",)

    def __init__(self, options: dict[str, str], spec: str):
        super().__init__(options, spec)
        # Szegedy et al.'s eps = 0.1 spread over K = 2 outcomes puts 0.05 on the other side
        self.alpha = self.option("alpha", "0.05", low=0.0, high=0.5, high_open=True)

    def settings(self) -> dict:
        return {"alpha": self.alpha}

    def targets(self, idx: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return (1 - 2 * self.alpha) * y + self.alpha
