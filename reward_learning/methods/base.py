"""The method interface, and PEBBLE's update as its plain instance.

A method changes what one gradient step does to a batch, at five seams, each a hook with PEBBLE's
behaviour as the default: the targets (label smoothing, RIME's flips), per-pair weights or a
selection (co-teaching, RIME), the per-pair loss (GCE, SCE, forward correction), extra inputs and
loss terms (SURF's unlabelled pairs and crops), and per-epoch state (RIME's bounds, co-teaching's
kept share, the noise rate of forward,eps=auto). ``reward_learning.trainer.member_loss`` runs the
hooks in that order, with MCP mixup (``--mixup``) applied to the batch after the targets and weights,
so MCP composes with every method.

Shapes: ``...`` is () for one member (the trainer's loop mode) or (M,) for all members (batched).
x: (..., B, 2, H, D) both segments' features; y: (..., B, 2) label distributions; idx: (..., B)
int64 indices into the training pairs; logits: (..., N, 2).

A method sees the run through a ``TrainingView`` handed over at bind time (the training labels and
corrupted flags, every member's logits on the training and validation pairs, its random stream, the
device and the segment store), never the trainer itself: the trainer owns the loop and imports the
methods, not the other way round.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from prefdata.common.spec import unknown_option, value
from reward_learning.losses import pair_cross_entropy, segment_logits

MemberReward = Callable[[torch.Tensor], torch.Tensor]
"""(..., R, D) rows -> (..., R) per-step rewards of the member(s) being trained (or of their peers)."""


@dataclass(frozen=True)
class TrainingView:
    """What a method may read of the run it trains in. N training pairs, V validation pairs, M members."""

    label: torch.Tensor
    """(N, 2) float32 label distributions of the training pairs, on the device."""
    corrupted: torch.Tensor | None
    """(N,) bool: which training labels the dataset knows to be corrupted; None where it does not know."""
    train_logits: Callable[[], torch.Tensor]
    """Every member's current logits on the training pairs, without gradients: () -> (M, N, 2)."""
    val_label: torch.Tensor
    """(V, 2) float32 label distributions of the validation pairs (V may be 0), on the device."""
    val_logits: Callable[[], torch.Tensor]
    """Every member's current logits on the validation pairs, without gradients: () -> (M, V, 2)."""
    rng: np.random.Generator
    """The method's own random stream (the run's 'surf' stream), saved in every checkpoint."""
    device: torch.device
    gather: Callable[[torch.Tensor], torch.Tensor]
    """Segments' steps from the run's step store: first steps (..., 2) -> features (..., 2, H, D)."""
    segment_length: int
    """H, the stored segments' length in steps."""


class Method:
    """PEBBLE: soft cross-entropy of the Bradley-Terry segment sums against the given labels."""

    name = "pebble"
    keys: tuple[str, ...] = ()
    """The ``key=value`` options the method takes."""
    selects = False
    """True for methods that leave pairs out or flip labels: their epochs report kept_frac,
    flipped_frac, filter_precision and filter_recall."""
    needs_validation = False
    """True where the method reads the validation split (pebble-finetune's updates have none)."""

    def __init__(self, options: dict[str, str], spec: str):
        for key in options:
            if key not in self.keys:
                raise unknown_option(f"method {self.name}", key, spec, self.keys)
        self.spec, self.options = spec, options

    def option(self, key: str, default: str, kind: type = float, **check: Any) -> Any:
        """The value of option ``key`` (``default`` where not given), read by the grammar's one value
        parser (``prefdata.common.spec.value``: ``kind``, bounds, words)."""
        return value(f"method {self.name}", key, self.options.get(key, default), kind, **check)

    # -- settings
    def settings(self) -> dict:
        """The resolved settings, for config.json."""
        return {}

    def prepare(self, dataset: dict, pool_offsets) -> None:
        """Resolve dataset-dependent settings. dataset: config.json's dataset identity (env,
        segment_length, ...); pool_offsets: (E + 1,) episode offsets of the trainer's step store."""

    def bind(self, view: TrainingView) -> None:
        """Called once the trainer exists (its pairs, model and validation split are there)."""
        self.view = view

    # -- per-epoch state
    def start_epoch(self, epoch: int, state: dict) -> None:
        """Before an epoch's first step. ``state`` is JSON-able, saved in every checkpoint, so a
        resumed run continues from the same method state."""

    def end_epoch(self, metrics: dict, state: dict) -> None:
        """After the epoch's validation: add the method's keys to ``metrics``, update ``state``."""

    # -- one step
    def draw(self, members: int, batch: int, n_labelled: int) -> tuple[torch.Tensor, ...]:
        """The step's random parts, each (members, ...) on the device (SURF's crops and unlabelled
        pairs); ``n_labelled`` is the labelled rows per member after mixup."""
        return ()

    def targets(self, idx: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """The label distributions trained towards. -> (..., B, 2)."""
        return y

    def weights(self, idx: torch.Tensor, x: torch.Tensor, y: torch.Tensor, peer: MemberReward) -> torch.Tensor | None:
        """Per-pair weights (..., B), 0 leaving a pair out; None: every pair counts once."""
        return None

    def extra_inputs(self, draws: tuple[torch.Tensor, ...]) -> torch.Tensor | None:
        """Segments that go through the network with the batch: (..., U, 2, H, D), or None."""
        return None

    def logits(self, r: torch.Tensor, draws: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """Training logits from per-step rewards r: (..., N, 2, H) -> (..., N, 2)."""
        return segment_logits(r)

    def pair_loss(self, logits: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Per-pair loss (..., N)."""
        return pair_cross_entropy(logits, y)

    def extra_loss(self, r_extra: torch.Tensor, draws: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """The loss term of the extra inputs' per-step rewards (..., U, 2, H) -> (...)."""
        raise NotImplementedError
