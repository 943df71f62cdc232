"""The reward trainer with SURF's step (reward_learning.surf): ``reward-train --method surf``."""

from __future__ import annotations

import numpy as np
import torch

from reward_learning.batches import LabelledPairs, SegmentGather
from reward_learning.mixup import MixupSpec
from reward_learning.model import RewardEnsemble
from reward_learning.surf import SurfSpec, draw_crops, draw_unlabelled, surf_loss
from reward_learning.trainer import TrainConfig, Trainer


class SurfTrainer(Trainer):
    """The reward trainer with SURF's step; everything else (batch order, mixup draws, schedule,
    validation, checkpoints) is the plain trainer's. The crops and unlabelled pairs of a step are
    drawn from the run's 'surf' stream as the step starts, so a resumed run repeats them exactly."""

    def __init__(self, config: TrainConfig, mixup: MixupSpec, gather: SegmentGather, train: LabelledPairs,
                 val: LabelledPairs, model: RewardEnsemble, device: torch.device, surf: SurfSpec,
                 pool_offsets: np.ndarray, segment_length: int):
        super().__init__(config, mixup, gather, train, val, model, device)
        self.surf, self.pool_offsets, self.segment_length = surf, np.asarray(pool_offsets), segment_length
        self.rng: np.random.Generator | None = None
        self.pseudo = np.zeros(2)
        """(pseudo-labelled, unlabelled) pairs seen this epoch, summed over members."""

    def epoch(self, epoch: int, rngs: dict[str, np.random.Generator], first_step: int, bar) -> tuple[dict, int]:
        self.rng, self.pseudo = rngs["surf"], np.zeros(2)
        metrics, steps = super().epoch(epoch, rngs, first_step, bar)
        metrics["pseudo_label_rate"] = float(self.pseudo[0] / self.pseudo[1]) if self.pseudo[1] else None
        return metrics, steps

    def _draw(self, members: int, b: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """crops (M, B', 3), unlabelled starts (M, U, 2), their crops (M, U, 3) for one step."""
        H, crop = self.segment_length, self.surf.crop
        n_l = 2 * b if self.mixup.enabled and self.mixup.mode == "both" else b
        n_u = self.surf.mu * b
        crops = draw_crops(self.rng, members * n_l, H, crop).reshape(members, n_l, 3)
        starts = draw_unlabelled(self.rng, self.pool_offsets, members * n_u, H).reshape(members, n_u, 2)
        crops_u = draw_crops(self.rng, members * n_u, H, crop).reshape(members, n_u, 3)
        return tuple(torch.from_numpy(a).to(self.device) for a in (crops, starts, crops_u))

    def step(self, idx: torch.Tensor, lam: torch.Tensor | None, perm: torch.Tensor | None) -> torch.Tensor:
        members = self.config.members
        crops, u_start, crops_u = self._draw(members, idx.shape[1])
        start, y = self.train_start[idx], self.train_label[idx]  # (M, b, 2) each
        if self.batched:
            loss, correct, counted, kept = surf_loss(self.model, self.gather(start), y, crops, self.gather(u_start),
                                                     crops_u, self.surf, self.mixup, lam, perm)
            loss = loss.sum()
            loss.backward()
            stats = torch.stack([loss.detach(), correct.sum(), counted.sum()])
            kept = kept.sum()
        else:
            stats, kept = torch.zeros(3), torch.zeros(())
            for m in range(members):
                loss_m, correct, counted, kept_m = surf_loss(
                    lambda rows, m=m: self.model.member(m, rows), self.gather(start[m]), y[m], crops[m],
                    self.gather(u_start[m]), crops_u[m], self.surf, self.mixup,
                    None if lam is None else lam[m], None if perm is None else perm[m])
                loss_m.backward()
                stats += torch.stack([loss_m.detach(), correct, counted])
                kept += kept_m
        self.optimizer.step()
        self.optimizer.zero_grad(set_to_none=True)
        self.pseudo += (float(kept), members * u_start.shape[1])
        return stats
