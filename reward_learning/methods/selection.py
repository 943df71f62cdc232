"""What a selecting or flipping method reports each epoch: the kept and flipped shares, and how well
what it set aside (dropped or flipped) matches the dataset's ``corrupted`` flags."""

from __future__ import annotations

import torch


class FilterCounts:
    """Counts over the (member, pair) rows a method judged in an epoch, on the device (no host sync
    until ``metrics``)."""

    def __init__(self, device: torch.device):
        self.counts = torch.zeros(5, dtype=torch.float64, device=device)
        """rows, kept as given, flipped, set aside and corrupted, corrupted."""

    def add(self, kept: torch.Tensor, flipped: torch.Tensor, corrupted: torch.Tensor | None) -> None:
        """kept, flipped: bool (...) over the judged rows (a row is kept, flipped or left out);
        corrupted: the rows' flags, or None where the dataset has none."""
        aside = ~kept
        c = torch.zeros_like(kept) if corrupted is None else corrupted
        self.counts += torch.stack([torch.tensor(kept.numel(), dtype=torch.float64, device=kept.device),
                                    kept.sum().double(), flipped.sum().double(), (aside & c).sum().double(),
                                    c.sum().double()])

    def metrics(self, flags_known: bool) -> dict:
        """kept_frac, flipped_frac; filter_precision (share of the set-aside rows that are corrupted) and
        filter_recall (share of the corrupted rows set aside): None without flags or a denominator."""
        rows, kept, flipped, hit, corrupted = self.counts.tolist()
        aside = rows - kept
        return {"kept_frac": kept / rows if rows else None, "flipped_frac": flipped / rows if rows else None,
                "filter_precision": hit / aside if flags_known and aside else None,
                "filter_recall": hit / corrupted if flags_known and corrupted else None}
