"""The reward ensemble: M MLPs on concat(obs, act), LeakyReLU hidden layers, a tanh output; and
``RewardModel``, the one inference model around it (numpy in, numpy out) that every tool predicts
with: a loaded run (``reward_learning.load``) and the live ensemble of an online run alike.

Each layer's weights of all members are stacked in one tensor, ``weight_l: (M, in, out)`` and
``bias_l: (M, 1, out)``, so one Adam step updates every member, and the same parameters run either
as a loop of per-member matmuls (fastest on CPU: measured faster than batched matmuls there, see
docs/reward_learning.md) or as one batched matmul per layer (``baddbmm``, for GPUs where kernel
launches dominate).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from prefdata.common.errors import PrefDataError
from prefdata.rl import ops
from reward_learning.losses import preference_prob, segment_logits

NEGATIVE_SLOPE = 0.01
"""LeakyReLU slope: PyTorch's default, as in the PEBBLE / MCP reward models."""
PREDICT_CHUNK = 65536
"""Rows per forward pass in ``predict``: bounds memory whatever the input size."""


FUSED = "linear_leaky_relu" in ops.PRIVATE
"""oneDNN's fused linear + activation is in this PyTorch build and runs (x86 and ARM CPU builds;
probed by ``prefdata.rl.ops``)."""


def _hidden_layer(h: torch.Tensor, w: torch.Tensor, b: torch.Tensor, fused: bool) -> torch.Tensor:
    """leaky_relu(h @ w + b). h: (R, in), w: (in, out), b: (1, out)."""
    if fused and FUSED:
        return ops.linear_leaky_relu(h, w, b, NEGATIVE_SLOPE)
    return F.leaky_relu(torch.addmm(b, h, w), NEGATIVE_SLOPE)


def _member_forward(x: torch.Tensor, params: list[torch.Tensor], keep: bool,
                    fused: bool) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """One member's rewards (R,) from its (w, b) pairs in order; ``keep``: also return the inputs of
    every layer (the backward's saved activations); ``fused``: oneDNN's linear + LeakyReLU where
    this build has it."""
    h, acts = x, []
    n = len(params) // 2
    for k in range(n - 1):
        if keep:
            acts.append(h)
        h = _hidden_layer(h, params[2 * k], params[2 * k + 1], fused)
    acts.append(h)
    out = torch.tanh(torch.addmm(params[-1], h, params[-2]))
    return out.squeeze(-1), acts


class _MemberMLP(torch.autograd.Function):
    """One member's MLP with its backward written out. The gradients are autograd's own formulas
    for addmm, leaky_relu and tanh (mat1.t() @ grad for a weight, grad.sum(0) for a bias,
    grad @ mat2.t() for an input, the LeakyReLU mask read from its output, whose sign is its
    input's), so they equal the plain path's."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, *params: torch.Tensor) -> torch.Tensor:
        out, acts = _member_forward(x, list(params), keep=True, fused=True)
        ctx.save_for_backward(out, *acts, *params[0::2])
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        saved = ctx.saved_tensors
        n = (len(saved) - 1) // 2
        out, acts, weights = saved[0], saved[1:1 + n], saved[1 + n:]
        g = ops.tanh_backward(grad.unsqueeze(-1), out.unsqueeze(-1))
        grads: list[torch.Tensor | None] = [None] * (2 * n)
        for k in range(n - 1, -1, -1):
            if ctx.needs_input_grad[1 + 2 * k]:
                grads[2 * k] = acts[k].t().mm(g)
            if ctx.needs_input_grad[2 + 2 * k]:
                grads[2 * k + 1] = g.sum(0, keepdim=True)
            if k > 0:
                g = ops.leaky_relu_backward(g.mm(weights[k].t()), acts[k], NEGATIVE_SLOPE, True)
        gx = g.mm(weights[0].t()) if ctx.needs_input_grad[0] else None
        return (gx, *grads)


class RewardEnsemble(nn.Module):
    """``members`` MLPs ``in_dim -> hidden x layers -> 1`` with tanh output (rewards in [-1, 1])."""

    def __init__(self, in_dim: int, hidden: int = 256, layers: int = 3, members: int = 3):
        super().__init__()
        self.in_dim, self.hidden, self.layers, self.members = in_dim, hidden, layers, members
        sizes = [in_dim] + [hidden] * layers + [1]
        self.weights = nn.ParameterList(
            nn.Parameter(torch.empty(members, a, b)) for a, b in zip(sizes[:-1], sizes[1:]))
        self.biases = nn.ParameterList(nn.Parameter(torch.empty(members, 1, b)) for b in sizes[1:])

    def reset_parameters(self, generator: torch.Generator) -> None:
        """nn.Linear's default initialisation, drawn from an explicit generator: weights and biases
        uniform in +-1/sqrt(fan_in) (kaiming_uniform with a = sqrt(5) gives the same bound)."""
        with torch.no_grad():
            for w, b in zip(self.weights, self.biases):
                bound = 1.0 / math.sqrt(w.shape[1])
                w.uniform_(-bound, bound, generator=generator)
                b.uniform_(-bound, bound, generator=generator)

    def member(self, m: int, x: torch.Tensor, fused: bool = False) -> torch.Tensor:
        """Member ``m``'s per-step reward. x: (R, in_dim) -> (R,).

        Under autograd (training) the member runs as ``_MemberMLP``: on CPU its hidden layers are
        oneDNN's linear with the LeakyReLU fused in (one pass over each layer's output instead of
        three) and its backward is written out, the same operations autograd would run without
        its bookkeeping. Without gradients it runs the plain addmm path unless ``fused`` (the
        trainer's per-epoch metrics): every prediction a tool makes is the plain path's, bit for
        bit. docs/reward_learning.md gives the speed and where the two paths agree exactly."""
        params = self._member_params(m)
        if torch.is_grad_enabled() and any(p.requires_grad for p in params):
            return _MemberMLP.apply(x, *params)
        return _member_forward(x, params, keep=False, fused=fused)[0]

    def reference_member(self, m: int, x: torch.Tensor) -> torch.Tensor:
        """Member ``m`` on the plain path under autograd too: addmm, LeakyReLU and tanh, differentiated
        by autograd. The reference the training path of ``member`` equals (tests/test_ops.py).
        x: (R, in_dim) -> (R,)."""
        return _member_forward(x, self._member_params(m), keep=False, fused=False)[0]

    def _member_params(self, m: int) -> list[torch.Tensor]:
        """Member ``m``'s (w, b) of every layer in order."""
        return [t for w, b in zip(self.weights, self.biases) for t in (w[m], b[m])]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Every member at once with batched matmuls. x: (M, R, in_dim) -> (M, R)."""
        h = x
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, w)
            h = torch.tanh(h) if k == last else F.leaky_relu(h, NEGATIVE_SLOPE)
        return h.squeeze(-1)

    def all_members(self, x: torch.Tensor, fused: bool = False) -> torch.Tensor:
        """Every member on the same inputs, looping over members. x: (R, in_dim) -> (M, R)."""
        return torch.stack([self.member(m, x, fused) for m in range(self.members)])


class RewardModel:
    """A reward ensemble for inference (numpy in, numpy out); satisfies
    ``prefdata.reward_model.RewardModelProtocol``.

    Attributes: ``model`` (the RewardEnsemble), ``obs_dim``, ``act_dim``, ``members``, ``config`` (the
    resolved training config), ``dataset`` (path and sha256 of the training data, dims, domain),
    ``info`` (all of config.json), ``summary`` (summary.json), ``run_dir`` and ``epoch``: where it was
    loaded from (None for a live ensemble, such as an online run's).
    """

    def __init__(self, model: RewardEnsemble, obs_dim: int, act_dim: int, *, info: dict | None = None,
                 summary: dict | None = None, run_dir: Path | None = None, epoch: int | None = None):
        if model.in_dim != obs_dim + act_dim:
            raise PrefDataError(f"reward model: input size {model.in_dim} != obs_dim + act_dim = {obs_dim + act_dim}")
        self.model, self.obs_dim, self.act_dim, self.members = model, int(obs_dim), int(act_dim), model.members
        self.info: dict = info if info is not None else {}
        self.summary: dict = summary if summary is not None else {}
        self.config: dict = self.info.get("config", {})
        self.dataset: dict = self.info.get("dataset", {})
        self.run_dir = run_dir
        self.epoch = epoch
        """The snapshot's epoch (``load(run, epoch=E)``), None for the final weights."""

    def __repr__(self) -> str:
        where = "live" if self.run_dir is None else repr(str(self.run_dir))
        mixup = self.info.get("mixup", {}).get("spec")
        return (f"RewardModel({where}, members={self.members}, obs_dim={self.obs_dim}, act_dim={self.act_dim}"
                + ("" if mixup is None else f", mixup={mixup!r}") + ")")

    def _inputs(self, obs, act) -> tuple[np.ndarray, tuple[int, ...]]:
        obs = np.asarray(obs, dtype=np.float32)
        act = np.asarray(act, dtype=np.float32)
        if obs.ndim < 1 or obs.shape[-1] != self.obs_dim or act.ndim < 1 or act.shape[-1] != self.act_dim:
            raise PrefDataError(f"predict: expected obs (..., {self.obs_dim}) and act (..., {self.act_dim}), "
                                f"got {obs.shape} and {act.shape}")
        if obs.shape[:-1] != act.shape[:-1]:
            raise PrefDataError(f"predict: obs {obs.shape} and act {act.shape} differ in their leading dims")
        if not (np.all(np.isfinite(obs)) and np.all(np.isfinite(act))):
            raise PrefDataError("predict: obs or act contains NaN or infinite values")
        lead = obs.shape[:-1]
        return np.concatenate([obs.reshape(-1, self.obs_dim), act.reshape(-1, self.act_dim)], axis=1), lead

    @torch.no_grad()
    def predict_members(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """Every member's per-step reward. obs: (..., obs_dim), act: (..., act_dim) -> (M, ...) float32."""
        x, lead = self._inputs(obs, act)
        out = np.empty((self.members, len(x)), dtype=np.float32)
        for a in range(0, len(x), PREDICT_CHUNK):
            out[:, a:a + PREDICT_CHUNK] = self.model.all_members(torch.from_numpy(x[a:a + PREDICT_CHUNK])).numpy()
        return out.reshape((self.members,) + lead)

    def predict(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """Ensemble-mean per-step reward. obs: (..., obs_dim), act: (..., act_dim) -> (...) float32."""
        return self.predict_members(obs, act).mean(axis=0)

    def preference_prob_members(self, obs0: np.ndarray, act0: np.ndarray, obs1: np.ndarray,
                                act1: np.ndarray) -> np.ndarray:
        """Each member's P(second segment preferred). obs0, obs1: (N, H, obs_dim); act0, act1:
        (N, H, act_dim) -> (M, N) float32."""
        shapes = [np.shape(a) for a in (obs0, act0, obs1, act1)]
        if any(len(s) != 3 for s in shapes) or shapes[0][:2] != shapes[2][:2] or shapes[1][:2] != shapes[3][:2]:
            raise PrefDataError(f"preference_prob: expected four (N, H, dim) arrays of equal N and H, got {shapes}")
        r0 = torch.from_numpy(self.predict_members(obs0, act0))  # (M, N, H)
        r1 = torch.from_numpy(self.predict_members(obs1, act1))
        logits = torch.stack([segment_logits(r0), segment_logits(r1)], dim=-1)
        return preference_prob(logits).numpy()

    def preference_prob(self, obs0: np.ndarray, act0: np.ndarray, obs1: np.ndarray, act1: np.ndarray) -> np.ndarray:
        """Ensemble-mean P(second segment preferred) (mean of the members' probabilities). Each
        input (N, H, dim) -> (N,) float32."""
        return self.preference_prob_members(obs0, act0, obs1, act1).mean(axis=0)
