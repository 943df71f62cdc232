"""The reward ensemble: M MLPs on concat(obs, act), LeakyReLU hidden layers, a tanh output.

Each layer's weights of all members are stacked in one tensor, ``weight_l: (M, in, out)`` and
``bias_l: (M, 1, out)``, so one Adam step updates every member, and the same parameters run either
as a loop of per-member matmuls (fastest on CPU: measured faster than batched matmuls there, see
docs/reward_learning.md) or as one batched matmul per layer (``baddbmm``, for GPUs where kernel
launches dominate).
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

NEGATIVE_SLOPE = 0.01
"""LeakyReLU slope: PyTorch's default, as in the PEBBLE / MCP reward models."""


class RewardEnsemble(nn.Module):
    """``members`` MLPs ``in_dim -> hidden x layers -> 1`` with tanh output (rewards in [-1, 1])."""

    def __init__(self, in_dim: int, hidden: int = 256, layers: int = 3, members: int = 3):
        super().__init__()
        self.in_dim, self.hidden, self.layers, self.members = in_dim, hidden, layers, members
        sizes = [in_dim] + [hidden] * layers + [1]
        self.weights = nn.ParameterList(
            nn.Parameter(torch.empty(members, a, b)) for a, b in zip(sizes[:-1], sizes[1:]))
        self.biases = nn.ParameterList(nn.Parameter(torch.empty(members, 1, b)) for b in sizes[1:])

    def reset_parameters(self, generator: torch.Generator) -> None:
        """nn.Linear's default initialisation, drawn from an explicit generator: weights and biases
        uniform in +-1/sqrt(fan_in) (kaiming_uniform with a = sqrt(5) gives the same bound)."""
        with torch.no_grad():
            for w, b in zip(self.weights, self.biases):
                bound = 1.0 / math.sqrt(w.shape[1])
                w.uniform_(-bound, bound, generator=generator)
                b.uniform_(-bound, bound, generator=generator)

    def member(self, m: int, x: torch.Tensor) -> torch.Tensor:
        """Member ``m``'s per-step reward. x: (R, in_dim) -> (R,)."""
        h = x
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.addmm(b[m], h, w[m])
            h = torch.tanh(h) if k == last else F.leaky_relu(h, NEGATIVE_SLOPE)
        return h.squeeze(-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Every member at once with batched matmuls. x: (M, R, in_dim) -> (M, R)."""
        h = x
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, w)
            h = torch.tanh(h) if k == last else F.leaky_relu(h, NEGATIVE_SLOPE)
        return h.squeeze(-1)

    def all_members(self, x: torch.Tensor) -> torch.Tensor:
        """Every member on the same inputs, looping over members. x: (R, in_dim) -> (M, R)."""
        return torch.stack([self.member(m, x) for m in range(self.members)])
