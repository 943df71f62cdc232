"""What defines a reward-model training run, and where one stands: ``TrainConfig`` (every setting of
``reward-train``), the step ``Plan`` it implies, and the ``State`` a checkpoint saves. The run folder
(reward_learning.run) writes them, the trainer (reward_learning.trainer) follows them; this module
imports neither, nor PyTorch until a config is made (the methods compute in PyTorch), so that
``reward-train`` reads its options and refuses bad files without it."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from prefdata.common.errors import PrefDataError
from reward_learning.mixup import MixupSpec, parse_mixup

if TYPE_CHECKING:
    from reward_learning.methods.base import Method

SCHEDULES = ("pebble", "mcp")
ENSEMBLE_MODES = ("auto", "loop", "batched")


@dataclass
class TrainConfig:
    """Everything that defines a reward-model training run (``reward-train --help``)."""

    hidden: int = 256
    """Units per hidden layer (paper: 256)."""
    layers: int = 3
    """Hidden layers per member (paper: 3)."""
    members: int = 3
    """Ensemble members (paper: 3); each sees its own permutation of the pairs."""
    lr: float = 3e-4
    """Adam learning rate, one optimiser over all members (paper: 3e-4)."""
    batch: int = 128
    """Pairs per member per gradient step (paper: 128)."""
    epochs: int = 50
    """'pebble': the most epochs (PEBBLE's reward_update); 'mcp': iterations = ceil(epochs * n_train / batch)."""
    schedule: str = "pebble"
    """'pebble' (epochs, early stop once the epoch's training accuracy exceeds early_stop_acc) or
    'mcp' (a fixed number of iterations in full batches, no early stop)."""
    early_stop_acc: float = 0.97
    """Training accuracy above which the 'pebble' schedule stops (PEBBLE: 0.97)."""
    mixup: str = "none"
    """'none' (PEBBLE) or an MCP spec such as 'beta=8' or 'beta=0.5,mode=mixed-only,lambda=per-pair'
    (see reward_learning.mixup); beta=auto takes 8 for DMControl, 0.5 for Meta-world."""
    method: str = "pebble"
    """NAME[,key=value...]: 'pebble' (labelled pairs only; with --mixup: MCP), 'surf' (SURF, paper Table 3;
    e.g. 'surf,mu=4,tau=0.99,crop=45-55,weight=1'; with --mixup: MCP + SURF), or a robust learner: see
    docs/methods.md for every name, its settings and defaults."""
    save_every: int = 0
    """Keep the weights every K epochs in snapshots/epoch-NNNN.safetensors (0: none); `reward-eval RUN
    --epoch E` evaluates one."""
    metrics_every: int = 1
    """Validation and memorisation metrics every K epochs and at the last one (1: every epoch). They are
    forward passes over the validation and the training pairs: with 100 labels an epoch is one step,
    and measuring every epoch costs about a third as much as training. adapt=calibration validates
    every epoch whatever K is (its beta follows the validation confidence)."""
    seed: int = 0
    """Master seed: same seed, data, threads and machine give identical weights."""
    threads: int = 1
    """PyTorch intra-op threads (1 measured best on shared 2-core machines: docs/reward_learning.md)."""
    device: str = "cpu"
    """'cpu' or 'cuda' (pool, pairs and all random draws of an epoch live on the device)."""
    ensemble: str = "auto"
    """'loop' (members one after another, per-member backward: fastest on CPU), 'batched' (one
    batched matmul per layer for all members: fewer kernel launches on a GPU), 'auto' (batched on
    cuda, loop on cpu). Same maths; results agree to float rounding."""
    val_fraction: float = 0.1
    """Fraction of the distinct segment pairs held out for validation (0: none)."""
    val_max_pairs: int = 10000
    """Cap on held-out pairs, so that validating a huge dataset each epoch stays cheap."""
    annotators: str = "all"
    """Which labels train: 'all' rows, one annotator (name or id), or 'majority' per segment pair."""
    max_steps: int | None = None
    """Stop after this many gradient steps in all (benchmarks, smoke runs); None: the schedule decides."""
    command: str = ""
    """The command line, recorded in config.json."""

    def __post_init__(self) -> None:
        for name in ("hidden", "layers", "members", "batch", "epochs", "threads", "val_max_pairs", "metrics_every"):
            if int(getattr(self, name)) < 1:
                raise PrefDataError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise PrefDataError(f"lr must be > 0, got {self.lr}")
        if self.schedule not in SCHEDULES:
            raise PrefDataError(f"schedule must be one of {', '.join(SCHEDULES)}, got {self.schedule!r}")
        if not (0.0 <= self.val_fraction < 1.0):
            raise PrefDataError(f"val_fraction must lie in [0, 1), got {self.val_fraction}")
        if self.seed < 0:
            raise PrefDataError(f"seed must be >= 0, got {self.seed}")
        if self.max_steps is not None and self.max_steps < 1:
            raise PrefDataError(f"max_steps must be >= 1, got {self.max_steps}")
        if self.ensemble not in ENSEMBLE_MODES:
            raise PrefDataError(f"ensemble must be one of {', '.join(ENSEMBLE_MODES)}, got {self.ensemble!r}")
        if self.device != "cpu" and not self.device.startswith("cuda"):
            raise PrefDataError(f"device must be 'cpu' or 'cuda[:N]', got {self.device!r}")
        if self.save_every < 0:
            raise PrefDataError(f"save_every must be >= 0, got {self.save_every}")
        # the specs, parsed once here: the run reads these, never the strings again
        self.mixup_spec: MixupSpec = parse_mixup(self.mixup)
        """``mixup`` parsed; its beta=auto is resolved from the dataset's domain (MixupSpec.resolve)."""
        from reward_learning.methods import parse_method  # the registry's modules import PyTorch

        self._method = parse_method(self.method)

    def new_method(self) -> Method:
        """A fresh, unbound instance of the parsed ``method`` (each run binds its own)."""
        return copy.deepcopy(self._method)


@dataclass
class Plan:
    """How many steps each epoch takes."""

    n_train: int
    steps_per_epoch: int
    total_steps: int
    """'mcp': the fixed iteration count; 'pebble': epochs * steps_per_epoch, the most it may take."""
    epochs: int

    def steps_in(self, epoch: int) -> int:
        return min(self.steps_per_epoch, self.total_steps - epoch * self.steps_per_epoch)


def make_plan(config: TrainConfig, n_train: int) -> Plan:
    spe = math.ceil(n_train / config.batch)
    if config.schedule == "pebble":
        total = config.epochs * spe
    else:
        total = math.ceil(config.epochs * n_train / config.batch)
    if config.max_steps is not None:
        total = min(total, config.max_steps)
    return Plan(n_train=n_train, steps_per_epoch=spe, total_steps=total, epochs=math.ceil(total / spe))


@dataclass
class State:
    """Where a run stands; saved in the checkpoint beside tensors and generator states."""

    epoch: int = 0
    step: int = 0
    stopped: str = ""
    last_metrics: dict = field(default_factory=dict)
    method_state: dict = field(default_factory=dict)
    """The method's per-epoch state (reward_learning.methods.base.Method.start_epoch)."""
