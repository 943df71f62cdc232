"""``--method forward,eps=E``: forward noise correction (Patrini et al., CVPR 2017) for symmetric
label flips: the likelihood of a given label is P_given = (1 - E) P + E (1 - P), with P the
Bradley-Terry probability, so the model itself is fitted to the clean preferences.

``eps=auto`` estimates E by maximum likelihood on the validation split before every epoch after the
first: the E in {0, 0.005, ..., 0.495} that maximises the mean log-likelihood of the validation
labels under P_given with the current ensemble-mean P (the first epoch trains with E = 0, when the
untrained model cannot tell noise from its own error). The validation labels are as noisy as the
training labels and the model never trained on them, so their disagreement with a model that fits
the clean preferences is the noise rate.
"""

from __future__ import annotations

import torch

from prefdata.common.errors import PrefDataError
from reward_learning.losses import preference_prob
from reward_learning.methods.base import Method, TrainingView

EPS_GRID = torch.arange(100, dtype=torch.float64) / 200
"""The candidate noise rates of eps=auto: 0, 0.005, ..., 0.495."""


def corrected_log_likelihood(logits: torch.Tensor, eps: float | torch.Tensor) -> torch.Tensor:
    """log P_given per side, log((1 - 2E) softmax + E), computed in log space so that E = 0 is exactly
    log_softmax. logits: (..., 2) -> (..., 2)."""
    eps = torch.as_tensor(eps, dtype=logits.dtype, device=logits.device)
    return torch.logaddexp(torch.log1p(-2 * eps) + torch.log_softmax(logits, dim=-1), torch.log(eps))


def estimate_flip_rate(p: torch.Tensor, label: torch.Tensor) -> float:
    """The E of EPS_GRID that maximises the mean log-likelihood of the labels under
    P_given = (1 - 2E) p + E. p: (N,) P(second preferred); label: (N, 2) distributions."""
    p, y = p.double(), label.double()
    grid = EPS_GRID.to(p.device)[:, None]
    p_given = (1 - 2 * grid) * p + grid  # (G, N)
    ll = (torch.xlogy(y[:, 1], p_given) + torch.xlogy(y[:, 0], 1 - p_given)).mean(-1)  # 0 log 0 = 0
    return float(EPS_GRID[int(ll.argmax())])


class Forward(Method):
    name = "forward"
    keys = ("eps",)

    def __init__(self, options: dict[str, str], spec: str):
        super().__init__(options, spec)
        # the paper estimates its transition matrix from the data; 'auto' is that, for one flip rate
        eps = self.option("eps", "auto", low=0.0, high=0.5, high_open=True, words={"auto": None})
        self.auto = self.needs_validation = eps is None
        self.eps = 0.0 if eps is None else eps

    def settings(self) -> dict:
        return {"eps": "auto" if self.auto else self.eps}

    def bind(self, view: TrainingView) -> None:
        super().bind(view)
        if self.needs_validation and len(view.val_label) == 0:
            raise PrefDataError("method forward: eps=auto estimates the noise rate on the validation split, and "
                                "there is none; give --val-fraction > 0 or eps=E")

    def start_epoch(self, epoch: int, state: dict) -> None:
        if not self.auto:
            return
        if state.get("epochs", 0) > 0:
            p = preference_prob(self.view.val_logits()).mean(0)  # (V,) ensemble mean
            state["eps"] = estimate_flip_rate(p, self.view.val_label)
        self.eps = state.get("eps", 0.0)

    def end_epoch(self, metrics: dict, state: dict) -> None:
        state["epochs"] = state.get("epochs", 0) + 1
        metrics["noise_rate"] = self.eps

    def pair_loss(self, logits: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return -(y * corrected_log_likelihood(logits, self.eps)).sum(-1)
