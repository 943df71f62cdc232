"""``--method coteach,forget=F,warmup=K``: co-teaching (Han et al., NeurIPS 2018) across the ensemble.

Every step, member m trains only on the pairs of its batch that its peer, member (m + 1) mod M, finds
easiest: the round(R b) pairs of smallest peer loss (soft cross-entropy against the label), with the
kept share R = 1 - F min(t / K, 1) falling from 1 to 1 - F over the first K epochs (t: epochs done).
Peers disagree on what they have memorised, so each filters the noise the other would fit. The
paper's two networks become a ring of M members; with one member it is plain self-paced small-loss
selection. F is the paper's tau, the expected noise rate; K = 10 is its T_k.
"""

from __future__ import annotations

import torch

from reward_learning.losses import pair_cross_entropy, segment_logits
from reward_learning.methods.base import MemberReward, Method
from reward_learning.methods.selection import FilterCounts


class Coteach(Method):
    name = "coteach"
    keys = ("forget", "warmup")
    selects = True

    def __init__(self, options: dict[str, str], spec: str):
        super().__init__(options, spec)
        self.forget = self.option("forget", "0.2", low=0.0, high=1.0, high_open=True)
        self.warmup = self.option("warmup", "10", int, low=1)
        self.keep = 1.0

    def settings(self) -> dict:
        return {"forget": self.forget, "warmup": self.warmup}

    def start_epoch(self, epoch: int, state: dict) -> None:
        self.keep = 1.0 - self.forget * min(state.get("epochs", 0) / self.warmup, 1.0)
        self.counts = FilterCounts(self.view.device)

    def weights(self, idx: torch.Tensor, x: torch.Tensor, y: torch.Tensor, peer: MemberReward) -> torch.Tensor:
        b = y.shape[-2]
        with torch.no_grad():
            lead = x.shape[:-4]
            r = peer(x.reshape(lead + (-1, x.shape[-1]))).reshape(x.shape[:-1])
            loss = pair_cross_entropy(segment_logits(r), y)  # (..., b)
        k = max(1, round(self.keep * b))
        chosen = loss.argsort(dim=-1, stable=True)[..., :k]
        w = torch.zeros_like(loss).scatter(-1, chosen, 1.0)
        corrupted = self.view.corrupted
        kept = w > 0
        self.counts.add(kept, torch.zeros_like(kept), None if corrupted is None else corrupted[idx])
        return w

    def end_epoch(self, metrics: dict, state: dict) -> None:
        state["epochs"] = state.get("epochs", 0) + 1
        metrics["keep_share"] = self.keep
        metrics.update(self.counts.metrics(self.view.corrupted is not None))
