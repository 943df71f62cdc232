"""MCP: mixing labelled preferences (paper Section 3, Eq. 5-7, Algorithm 1).

A mixed preference blends two labelled pairs p_i and p_j with one ratio lambda ~ Beta(beta, beta):
both segments step by step (SegMix, Eq. 5-6) and the label distributions (Eq. 7). Algorithm 1 draws
ONE lambda and ONE shuffle of the batch per gradient step; each ensemble member here gets its own
lambda and shuffle, since each member also gets its own batch. ``lambda=per-pair`` draws one lambda
per pair instead (a variant beyond the paper).

Spec grammar (``--mixup``): ``none``; or comma-separated ``key=value`` with keys
``beta`` (a float > 0, or ``auto``: 8 for DMControl, 0.5 for Meta-world, paper appendix D.3),
``mode`` (``both``: loss on original plus mixed pairs, Eq. 8; ``mixed-only``: the appendix D.5
ablation), ``lambda`` (``per-batch``, Algorithm 1; ``per-pair``) and ``adapt`` (``none``; ``calibration``:
the adaptive beta below). ``mcp`` is ``beta=auto``; ``mcp,KEY=VALUE`` overrides it.

Adaptive beta (``adapt=calibration``, beyond the paper, which names an adaptive beta as future work):
before each epoch after the first, beta is multiplied by the previous epoch's overconfidence ratio on
the validation split, (val_conf - 0.5) / (val_acc - 0.5), clipped to [1/2, 2] per epoch and to
[beta / 64, 64 beta] overall. MCP's purpose is calibrated confidence, and the ensemble fitting noisy
labels shows first as confidence running ahead of its accuracy on held-out labels: more mixing
(larger beta: lambda nearer 0.5, targets nearer (0.5, 0.5)) then damps it, less mixing lets an
underconfident model sharpen. It needs only the validation labels, no noise-rate estimate.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from prefdata.common.errors import PrefDataError
from prefdata.common.spec import parse_spec, unknown_option, value

if TYPE_CHECKING:
    import torch

DOMAIN_BETA = {"dmc": 8.0, "metaworld": 0.5, "synthetic": 8.0}
"""Default beta per dataset domain (attrs['domain']): the paper's values; synthetic follows DMControl."""
MODES = ("both", "mixed-only")
LAMBDAS = ("per-batch", "per-pair")
ADAPTS = ("none", "calibration")
ADAPT_STEP, ADAPT_RANGE = 2.0, 64.0
"""adapt=calibration: the most beta changes in one epoch, and overall (factors either way)."""


@dataclass(frozen=True)
class MixupSpec:
    """A parsed ``--mixup`` spec."""

    enabled: bool = False
    """False is PEBBLE's plain training; True is MCP."""
    beta: float | None = None
    """Parameter of Beta(beta, beta); None means the dataset domain's default (see DOMAIN_BETA)."""
    mode: str = "both"
    """'both': mean loss over the original and the mixed batch (Eq. 8, as the official code:
    the two batches concatenated and averaged); 'mixed-only': the mixed batch alone."""
    lam: str = "per-batch"
    """'per-batch': one lambda per step and member (Algorithm 1); 'per-pair': one per pair."""
    adapt: str = "none"
    """'none': beta fixed; 'calibration': beta follows the validation overconfidence (module docstring)."""

    def __post_init__(self) -> None:
        if self.beta is not None and not (np.isfinite(self.beta) and self.beta > 0):
            raise PrefDataError(f"mixup: beta must be a finite number > 0, got {self.beta}")
        if self.mode not in MODES:
            raise PrefDataError(f"mixup: mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.lam not in LAMBDAS:
            raise PrefDataError(f"mixup: lambda must be one of {', '.join(LAMBDAS)}, got {self.lam!r}")
        if self.adapt not in ADAPTS:
            raise PrefDataError(f"mixup: adapt must be one of {', '.join(ADAPTS)}, got {self.adapt!r}")

    def resolve(self, domain: str) -> MixupSpec:
        """Fix ``beta`` from the dataset's domain when it was left to ``auto``."""
        if not self.enabled or self.beta is not None:
            return self
        if domain not in DOMAIN_BETA:
            raise PrefDataError(f"mixup: no default beta for domain {domain!r}; give beta=VALUE")
        return replace(self, beta=DOMAIN_BETA[domain])

    def to_spec(self) -> str:
        """The canonical spec string (parse_mixup(s.to_spec()) == s)."""
        if not self.enabled:
            return "none"
        beta = "auto" if self.beta is None else repr(float(self.beta))
        adapt = "" if self.adapt == "none" else f",adapt={self.adapt}"
        return f"beta={beta},mode={self.mode},lambda={self.lam}{adapt}"

    @property
    def beta_value(self) -> float:
        """``beta`` once resolved (``resolve``): what mixing draws with."""
        if self.beta is None:
            raise PrefDataError("mixup: beta=auto has not been resolved from the dataset's domain (MixupSpec.resolve)")
        return self.beta

    def adapted_beta(self, beta: float, val_conf: float | None, val_acc: float | None) -> float:
        """adapt=calibration's next beta after an epoch with these validation scores (unchanged
        without them, or where accuracy is at chance and the ratio means nothing)."""
        if val_conf is None or val_acc is None or val_acc <= 0.5:
            return beta
        ratio = min(max((val_conf - 0.5) / (val_acc - 0.5), 1 / ADAPT_STEP), ADAPT_STEP)
        return min(max(beta * ratio, self.beta_value / ADAPT_RANGE), self.beta_value * ADAPT_RANGE)


def parse_mixup(spec: str) -> MixupSpec:
    """Parse ``"none"``, ``"mcp"``, ``"beta=8"`` or ``"beta=8,mode=mixed-only,lambda=per-pair"``
    (``mcp,KEY=VALUE`` is beta=auto with overrides). Unknown keys or values raise PrefDataError."""
    parsed = parse_spec(spec.lower() if isinstance(spec, str) else spec, "mixup", "'none' or 'beta=8'")
    if parsed.name not in (None, "none", "mcp"):
        raise PrefDataError(f"mixup: unknown setting {parsed.name!r} in {spec!r}; use 'none', 'mcp' or key=value "
                            "items (beta, mode, lambda)")
    if parsed.name == "none":
        if parsed.options:
            raise PrefDataError(f"mixup: 'none' takes no options, got {spec!r}")
        return MixupSpec()
    fields: dict = {}
    for key, text in parsed.options.items():
        if key == "beta":
            fields["beta"] = value("mixup", "beta", text, low=0.0, low_open=True, words={"auto": None})
        elif key == "mode":
            fields["mode"] = text
        elif key == "lambda":
            fields["lam"] = text
        elif key == "adapt":
            fields["adapt"] = text
        else:
            raise unknown_option("mixup", key, spec, ("beta", "mode", "lambda", "adapt"))
    if "beta" not in fields and parsed.name != "mcp":
        raise PrefDataError(f"mixup: {spec!r} names no beta; use e.g. 'beta=8' or 'beta=auto'")
    return MixupSpec(enabled=True, **fields)


def draw_mixing(spec: MixupSpec, rng: np.random.Generator, steps: int, members: int,
                batch: int) -> tuple[np.ndarray, np.ndarray]:
    """The random parts of ``steps`` gradient steps at once, drawn in one fixed order.

    Returns lam: (steps, members, 1) float32 for 'per-batch' or (steps, members, batch) for
    'per-pair'; perm: (steps, members, batch) int64, a random shuffle of the batch positions.
    """
    n_lam = 1 if spec.lam == "per-batch" else batch
    lam = rng.beta(spec.beta_value, spec.beta_value, size=(steps, members, n_lam)).astype(np.float32)
    perm = rng.permuted(np.broadcast_to(np.arange(batch, dtype=np.int64), (steps, members, batch)), axis=-1)
    return lam, perm


def mix_pairs(x: torch.Tensor, y: torch.Tensor, lam: torch.Tensor,
              perm: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 5-7 over a batch: x~_i = lam_i x_i + (1 - lam_i) x_perm(i), y~ likewise.

    x: (..., B, 2, H, D) both segments' features; y: (..., B, 2) label distributions;
    lam: (..., 1) or (..., B); perm: (..., B) int64 (leading dims shared, e.g. members).
    Returns (x~, y~) of the shapes of x and y.
    """
    lead = perm.shape[:-1]
    idx_x = perm.reshape(lead + (perm.shape[-1], 1, 1, 1)).expand(x.shape)
    idx_y = perm.reshape(lead + (perm.shape[-1], 1)).expand(y.shape)
    lx = lam.reshape(lam.shape + (1, 1, 1))
    ly = lam.reshape(lam.shape + (1,))
    x_mix = lx * x + (1 - lx) * x.gather(len(lead), idx_x)
    y_mix = ly * y + (1 - ly) * y.gather(len(lead), idx_y)
    return x_mix, y_mix
