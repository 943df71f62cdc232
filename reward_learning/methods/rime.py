"""``--method rime``: RIME (Cheng et al., ICML 2024), robust reward learning by denoising
discrimination.

Before every epoch the ensemble-mean prediction p on every training pair gives its divergence from
the given label, KL = -sum_k y_k log p_k (the cross-entropy, the KL for a hard label). Pairs above the
upper bound -ln(tau) are confidently contradicted: their label is flipped for the epoch. Pairs under
the dynamic lower bound

    -ln(x) + alpha x + min(beta_t s, 3),   beta_t = max(beta_min, beta_max - (beta_max - beta_min) t / decay)

train as given; the rest sit the epoch out. x and s are running estimates (rate 0.1) of the largest
KL and the KL variance of the pairs trusted so far (both 0 at the start, so that the first epochs
trust every pair), t the epochs done. Defaults are the public code's DMControl settings: alpha 0.5,
beta_max 3, beta_min 1, tau 0.001.

What the offline version does not do: RIME's warm start (the reward model pre-trained on the
intrinsic rewards of PEBBLE's unsupervised exploration, to seed the first lower bound) needs an
online run; its learning-rate warm-up is left out; and the beta decay counts epochs (``decay``)
where the public code counts feedback sessions.
"""

from __future__ import annotations

import math

import torch

from reward_learning.losses import preference_prob
from reward_learning.methods.base import Method
from reward_learning.methods.selection import FilterCounts

RATE = 0.1
"""Update rate of the running KL statistics (the public code's)."""
UNCERTAINTY_CAP = 3.0
"""The public code's cap on the uncertainty term beta_t s."""


class Rime(Method):
    name = "rime"
    keys = ("alpha", "beta_max", "beta_min", "decay", "tau")
    selects = True

    def __init__(self, options: dict[str, str], spec: str):
        super().__init__(options, spec)
        self.alpha = self.option("alpha", "0.5", low=0.0)
        self.beta_max = self.option("beta_max", "3.0", low=0.0)
        self.beta_min = self.option("beta_min", "1.0", low=0.0, high=self.beta_max)
        self.decay = self.option("decay", "30", int, low=1)
        self.tau = self.option("tau", "0.001", low=0.0, high=0.5, low_open=True, high_open=True)

    def settings(self) -> dict:
        return {"alpha": self.alpha, "beta_max": self.beta_max, "beta_min": self.beta_min, "decay": self.decay,
                "tau": self.tau}

    def lower_bound(self, state: dict) -> float:
        t = state.get("epochs", 0)
        beta = max(self.beta_min, self.beta_max - (self.beta_max - self.beta_min) * t / self.decay)
        x, s = state.get("kl_max", 0.0), state.get("kl_var", 0.0)
        return -math.log(x + 1e-8) + self.alpha * x + min(beta * s, UNCERTAINTY_CAP)

    def start_epoch(self, epoch: int, state: dict) -> None:
        view = self.view
        p = preference_prob(view.train_logits()).mean(0)  # (N,) ensemble mean
        y = view.label
        eps = torch.finfo(p.dtype).tiny  # log 0 would make a certain contradiction infinitely far
        kl = -(y[:, 1] * torch.log(p.clamp_min(eps)) + y[:, 0] * torch.log((1 - p).clamp_min(eps)))
        self.flip = kl > -math.log(self.tau)
        self.trust = (kl < self.lower_bound(state)) & ~self.flip
        trusted = kl[self.trust]
        if trusted.numel():
            state["kl_max"] = (1 - RATE) * state.get("kl_max", 0.0) + RATE * float(trusted.max())
            state["kl_var"] = (1 - RATE) * state.get("kl_var", 0.0) + RATE * float(trusted.var(unbiased=False))
        self.counts = FilterCounts(view.device)
        self.counts.add(self.trust, self.flip, view.corrupted)

    def targets(self, idx: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return torch.where(self.flip[idx].unsqueeze(-1), y.flip(-1), y)

    def weights(self, idx, x, y, peer) -> torch.Tensor:
        return (self.trust[idx] | self.flip[idx]).to(y.dtype)

    def end_epoch(self, metrics: dict, state: dict) -> None:
        state["epochs"] = state.get("epochs", 0) + 1
        metrics.update(self.counts.metrics(self.view.corrupted is not None))
