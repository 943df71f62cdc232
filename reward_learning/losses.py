"""The Bradley-Terry preference model (paper Eq. 1) and its soft cross-entropy (Eq. 2)."""

from __future__ import annotations

import torch
from torch.nn import functional as F


def segment_logits(step_reward: torch.Tensor) -> torch.Tensor:
    """Bradley-Terry logits: each segment's summed reward. step_reward: (..., 2, H) -> (..., 2)."""
    return step_reward.sum(-1)


def pair_cross_entropy(logits: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
    """Per pair -sum_k y_k log softmax(logits)_k, so an equal label (0.5, 0.5) trains towards equal
    sums. logits, label: (..., N, 2) -> (..., N)."""
    return -(label * F.log_softmax(logits, dim=-1)).sum(-1)


def soft_cross_entropy(logits: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
    """Mean over pairs of ``pair_cross_entropy``. logits, label: (..., N, 2) -> (...,)."""
    return pair_cross_entropy(logits, label).mean(-1)


def correct_and_counted(scores: torch.Tensor, label: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Accuracy counts over the pairs with a strict preference (equal labels are not counted).
    scores: (..., N, 2) logits or probabilities (the larger side is the prediction); label:
    (..., N, 2) -> (correct, counted), each (...,) float."""
    strict = label[..., 1] != label[..., 0]
    agree = (scores[..., 1] > scores[..., 0]) == (label[..., 1] > label[..., 0])
    return (agree & strict).sum(-1).float(), strict.sum(-1).float()


def preference_prob(logits: torch.Tensor) -> torch.Tensor:
    """P(second segment preferred). logits: (..., 2) -> (...)."""
    return torch.sigmoid(logits[..., 1] - logits[..., 0])
