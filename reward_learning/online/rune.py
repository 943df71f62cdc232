"""RUNE: exploration from reward uncertainty (Liang et al., 2022; MCP paper Table 4).

The agent's reward on a sampled transition is the ensemble-mean learned reward plus an intrinsic
bonus, the ensemble's disagreement on that transition: ``r = mean_m r_m(s, a) + beta_t * std_m
r_m(s, a)``, with ``beta_t = beta_0 * (1 - rho) ** t`` decaying with the environment step t, so
exploration fades as the reward model settles. The bonus is computed on each SAC batch from the
live ensemble, so it always reflects the current model (the buffer keeps the plain mean reward).
The std is the population one (ddof 0) over the members.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from prefdata.common.errors import PrefDataError
from prefdata.rl.buffer import Batch
from reward_learning.model import RewardEnsemble


@dataclass(frozen=True)
class RuneSchedule:
    """The weight of the intrinsic bonus over time."""

    beta0: float = 0.05
    """Initial weight beta_0 (Table 4: 0.05)."""
    rho: float = 1e-5
    """Decay per environment step (Table 4: 1e-5)."""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.beta0) and self.beta0 >= 0):
            raise PrefDataError(f"rune: beta0 must be a finite number >= 0, got {self.beta0}")
        if not (0 <= self.rho < 1):
            raise PrefDataError(f"rune: rho must lie in [0, 1), got {self.rho}")

    def weight(self, step: int) -> float:
        """beta_t = beta_0 * (1 - rho) ** t."""
        return float(self.beta0 * (1.0 - self.rho) ** step)


@torch.no_grad()
def disagreement(ensemble: RewardEnsemble, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
    """Std over members of the per-step reward. obs: (B, obs_dim), act: (B, act_dim) -> (B, 1)."""
    r = ensemble.all_members(torch.cat([obs, act], dim=-1))  # (M, B)
    return r.std(dim=0, unbiased=False).unsqueeze(-1)


def with_bonus(batch: Batch, ensemble: RewardEnsemble, weight: float) -> Batch:
    """The batch with RUNE's intrinsic bonus added to its (learned) reward (B, 1)."""
    return batch._replace(reward=batch.reward + weight * disagreement(ensemble, batch.obs, batch.act))
