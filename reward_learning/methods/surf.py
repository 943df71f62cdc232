"""``--method surf``: semi-supervised reward learning with temporal cropping (Park et al., 2022; MCP paper Table 3).

Every gradient step each ensemble member, besides its labelled batch of ``B`` pairs, draws ``mu * B``
unlabelled pairs uniformly from the dataset's pool (any two segments of the stored length, never
shown to a teacher). Its own prediction on the full unlabelled segments gives a hard pseudo-label
where it is confident: max(P, 1 - P) >= tau. Both batches are then temporally cropped and trained
with the soft cross-entropy; the unlabelled loss is the mean over ALL unlabelled pairs with the
unconfident ones counting zero (FixMatch's convention, as the reference code), times its weight.

Cropping: a pair's two segments get ONE crop length, uniform in [lo, hi], so their reward sums have
the same number of terms and stay comparable; each segment gets its OWN start offset inside its
stored window, uniform in [0, H - length] (the reference code does the same). Independent offsets
are the point of the augmentation: the label judges the two behaviours, not their alignment in
time, so the model is taught to be invariant to shifting either window by a few steps. A crop lies
inside its stored segment and therefore inside its episode. Crops are masks over the stored H steps,
so one batch holds pairs of different lengths.

With MCP (``--mixup``), the labelled batch is mixed first and the original plus mixed pairs are then
cropped, as in the paper's MCP + SURF; unlabelled pairs are never mixed.

Settings (``--method surf,KEY=VALUE,...``, the one place they are given): keys ``mu`` (int >= 1),
``tau`` (float in (0.5, 1), or ``auto``: the per-env table below), ``crop`` (``LO-HI`` steps, or
``auto``: stored length minus 15 to minus 5, which is the paper's 60 -> [45, 55] and 35 -> [20, 30])
and ``weight`` (float >= 0, the unlabelled loss weight).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from types import SimpleNamespace

import numpy as np
import torch

from prefdata.common.errors import PrefDataError
from prefdata.common.spec import parse_spec, unknown_option, value
from prefdata.generate import sample_segments
from reward_learning.losses import soft_cross_entropy
from reward_learning.methods.base import Method

TAU_DEFAULT = 0.99
"""Pseudo-label threshold of every task not in TAU_BY_ENV (Table 3: 'Others')."""
TAU_BY_ENV = {"cheetah": 0.999, "window-open": 0.999, "sweep-into": 0.999}
"""Table 3's stricter threshold, keyed by the dataset's ``env`` attribute."""
CROP_SHORTER = (15, 5)
"""The default crop is the stored length minus 15 to minus 5 steps (Table 3 for both domains)."""


@dataclass(frozen=True)
class SurfSpec:
    """SURF's settings (``--method surf,...``); ``None`` fields are resolved from the dataset (``resolve``)."""

    mu: int = 4
    """Unlabelled pairs per labelled pair in each batch (Table 3: 4)."""
    tau: float | None = None
    """Confidence max(P, 1 - P) at or above which an unlabelled pair is pseudo-labelled; None: TAU_BY_ENV."""
    crop: tuple[int, int] | None = None
    """Inclusive (shortest, longest) crop length in steps; None: stored length - (15, 5)."""
    weight: float = 1.0
    """Weight of the unlabelled loss (Table 3: 1)."""

    def __post_init__(self) -> None:
        if self.mu < 1:
            raise PrefDataError(f"surf: mu must be an integer >= 1, got {self.mu}")
        if self.tau is not None and not (0.5 < self.tau < 1.0):
            raise PrefDataError(f"surf: tau must lie in (0.5, 1), got {self.tau}")
        if self.crop is not None and not (1 <= self.crop[0] <= self.crop[1]):
            raise PrefDataError(f"surf: crop must be LO-HI with 1 <= LO <= HI, got {self.crop}")
        if not (np.isfinite(self.weight) and self.weight >= 0):
            raise PrefDataError(f"surf: weight must be a finite number >= 0, got {self.weight}")

    def resolve(self, env: str, segment_length: int) -> SurfSpec:
        """Fix tau from the env and the crop from the stored segment length; check the crop fits."""
        tau = TAU_BY_ENV.get(env, TAU_DEFAULT) if self.tau is None else self.tau
        crop = self.crop
        if crop is None:
            crop = (segment_length - CROP_SHORTER[0], segment_length - CROP_SHORTER[1])
            if crop[0] < 1:
                raise PrefDataError(
                    f"surf: segments of {segment_length} steps are too short for the default crop (length - 15 "
                    f"to length - 5); give crop=LO-HI, or generate the dataset with a longer --segment-length "
                    "(the paper stores 60 steps for DMControl, 35 for Meta-world)")
        if crop[1] > segment_length:
            raise PrefDataError(f"surf: crop {crop[0]}-{crop[1]} is longer than the stored segments "
                                f"({segment_length} steps)")
        return replace(self, tau=tau, crop=crop)

    def to_spec(self) -> str:
        """The canonical spec string (parse_surf(s.to_spec()) == s)."""
        tau = "auto" if self.tau is None else repr(float(self.tau))
        crop = "auto" if self.crop is None else f"{self.crop[0]}-{self.crop[1]}"
        return f"mu={self.mu},tau={tau},crop={crop},weight={float(self.weight)!r}"


def parse_surf(spec: str) -> SurfSpec:
    """Parse ``"auto"`` or e.g. ``"mu=4,tau=0.99,crop=45-55,weight=1"`` (SURF's settings, the items after
    ``--method surf,``; ``SurfSpec.to_spec`` writes this form); unknown keys raise PrefDataError."""
    parsed = parse_spec(spec.lower() if isinstance(spec, str) else spec, "surf", "'auto' or 'mu=4,tau=0.99'")
    if parsed.name not in (None, "auto"):
        raise PrefDataError(f"surf: unknown setting {parsed.name!r} in {spec!r}; use 'auto' or key=value items "
                            f"({', '.join(SURF_KEYS)})")
    return surf_from_options(parsed.options, spec)


SURF_KEYS = ("mu", "tau", "crop", "weight")


def surf_from_options(options: dict[str, str], spec: str, what: str = "surf") -> SurfSpec:
    """A SurfSpec from parsed key=value items (``--method surf,...``); ``spec`` is quoted in errors."""
    fields: dict = {}
    for key, text in options.items():
        if key == "mu":
            fields["mu"] = value(what, key, text, int, low=1)
        elif key == "tau":
            fields["tau"] = value(what, key, text, low=0.5, high=1.0, low_open=True, high_open=True,
                                  words={"auto": None})
        elif key == "weight":
            fields["weight"] = value(what, key, text, low=0.0)
        elif key == "crop":
            if text == "auto":
                fields["crop"] = None
                continue
            lo, dash, hi = text.partition("-")
            if not dash:
                raise PrefDataError(f"{what}: crop must be LO-HI steps or 'auto', got {text!r} in {spec!r}")
            fields["crop"] = (value(what, "crop's LO", lo, int, low=1), value(what, "crop's HI", hi, int, low=1))
        else:
            raise unknown_option(what, key, spec, SURF_KEYS)
    return SurfSpec(**fields)


# ------------------------------------------------------------------------------------ random parts

def draw_crops(rng: np.random.Generator, n: int, segment_length: int, crop: tuple[int, int]) -> np.ndarray:
    """Crops of ``n`` pairs: (n, 3) int64 columns (length, offset of segment 0, offset of segment 1),
    one length per pair in [crop[0], crop[1]], independent offsets in [0, H - length]."""
    length = rng.integers(crop[0], crop[1] + 1, size=n)
    offset = rng.integers(0, segment_length - length + 1, size=(2, n))
    return np.stack([length, offset[0], offset[1]], axis=1).astype(np.int64)


def draw_unlabelled(rng: np.random.Generator, offsets: np.ndarray, n: int, segment_length: int) -> np.ndarray:
    """``n`` unlabelled pairs drawn uniformly from the pool (B-Pref's segment sampling).
    offsets: (E + 1,) the pool's episode offsets -> (n, 2) int64 flat first steps."""
    # sample_segments reads only the pool's episode lengths
    episode, start = sample_segments(SimpleNamespace(lengths=np.diff(offsets)), 2 * n, segment_length,  # type: ignore[arg-type]
                                     rng)
    return (offsets[episode] + start).reshape(n, 2)


def crop_mask(crops: torch.Tensor, segment_length: int) -> torch.Tensor:
    """Which stored steps each crop keeps. crops: (..., N, 3) as draw_crops -> (..., N, 2, H) float32."""
    t = torch.arange(segment_length, device=crops.device)
    offset = crops[..., 1:].unsqueeze(-1)  # (..., N, 2, 1)
    length = crops[..., :1].unsqueeze(-1)  # (..., N, 1, 1)
    return ((t >= offset) & (t < offset + length)).float()


# ---------------------------------------------------------------------------------------- the loss

def pseudo_labels(logits: torch.Tensor, tau: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Hard pseudo-labels where the model is confident.

    logits: (..., N, 2) Bradley-Terry logits -> (target (..., N, 2) float32, one-hot on the predicted
    preferred segment and all zero where max(P, 1 - P) < tau; keep (..., N) bool).
    """
    prob = torch.softmax(logits.detach(), dim=-1)
    confidence, choice = prob.max(dim=-1)
    keep = confidence >= tau
    target = torch.nn.functional.one_hot(choice, 2).to(prob.dtype) * keep.unsqueeze(-1)
    return target, keep


class Surf(Method):
    """SURF's step: the labelled loss on cropped pairs plus ``weight`` times the loss of the
    confidently pseudo-labelled unlabelled pairs. Its crops and unlabelled pairs are drawn from the
    run's 'surf' stream as each step starts, so a resumed run repeats them exactly."""

    name = "surf"
    keys = SURF_KEYS

    def __init__(self, options: dict[str, str], spec: str):
        super().__init__(options, spec)
        self.surf = surf_from_options(options, spec, "method surf")
        self.rng: np.random.Generator | None = None
        self.pool_offsets = np.zeros(1, np.int64)
        self.pseudo = np.zeros(2)
        """(pseudo-labelled, unlabelled) pairs seen this epoch, summed over members."""

    def prepare(self, dataset: dict, pool_offsets: np.ndarray) -> None:
        self.surf = self.surf.resolve(str(dataset.get("env") or ""), int(dataset["segment_length"]))
        self.pool_offsets = np.asarray(pool_offsets)

    def settings(self) -> dict:
        return {"spec": self.surf.to_spec(), **asdict(self.surf)}

    def start_epoch(self, epoch: int, state: dict) -> None:
        self.rng, self.pseudo = self.view.rng, np.zeros(2)

    def end_epoch(self, metrics: dict, state: dict) -> None:
        metrics["pseudo_label_rate"] = float(self.pseudo[0] / self.pseudo[1]) if self.pseudo[1] else None

    def draw(self, members: int, batch: int, n_labelled: int) -> tuple[torch.Tensor, ...]:
        """crops (M, B', 3), unlabelled starts (M, U, 2), their crops (M, U, 3)."""
        H, crop, n_u = self.view.segment_length, self.surf.crop, self.surf.mu * batch
        assert self.rng is not None and crop is not None, "prepare() and start_epoch() come first"
        crops = draw_crops(self.rng, members * n_labelled, H, crop).reshape(members, n_labelled, 3)
        starts = draw_unlabelled(self.rng, self.pool_offsets, members * n_u, H).reshape(members, n_u, 2)
        crops_u = draw_crops(self.rng, members * n_u, H, crop).reshape(members, n_u, 3)
        self.pseudo[1] += members * n_u
        return tuple(torch.from_numpy(a).to(self.view.device) for a in (crops, starts, crops_u))

    def extra_inputs(self, draws: tuple[torch.Tensor, ...]) -> torch.Tensor:
        return self.view.gather(draws[1])

    def logits(self, r: torch.Tensor, draws: tuple[torch.Tensor, ...]) -> torch.Tensor:
        return (r * crop_mask(draws[0], r.shape[-1])).sum(-1)

    def extra_loss(self, r_u: torch.Tensor, draws: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """Pseudo-labels from the full stored segments, the loss on their crops; the mean runs over
        ALL unlabelled pairs, the unconfident ones counting zero."""
        assert self.surf.tau is not None, "prepare() resolves tau"
        target, keep = pseudo_labels(r_u.sum(-1), self.surf.tau)
        self.pseudo[0] += float(keep.sum())
        return self.surf.weight * soft_cross_entropy((r_u * crop_mask(draws[2], r_u.shape[-1])).sum(-1), target)
