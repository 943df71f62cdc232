"""The networks of the RL agents and their gradients written out by hand.

``StackedMLP`` holds ``n`` MLPs of one shape as stacked weights, layer ``i`` as ``weight{i}`` (n, in,
out) and ``bias{i}`` (n, 1, out), so each layer of all ``n`` networks is one batched matmul (SAC's
twin critics, IQL's twin Q and its value network). ``forward_cached`` keeps the activations and
``backward`` turns the gradient of the outputs into the weights' gradients (and, if asked, the
inputs'), as autograd would, with no graph. Plain ``nn.Linear`` stacks (the actors) get the same
pair, ``linear_forward`` and ``linear_backward``. ``fused_adam`` steps a ``torch.optim.Adam`` with
given gradients through PyTorch's fused kernel, on the optimiser's own state. ReLU's backward and
the fused Adam step are private PyTorch kernels, reached through ``prefdata.rl.ops``.

ReLU between layers, none after the last. Every draw comes from a generator the caller owns.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from prefdata.rl import ops


def uniform_(t: torch.Tensor, fan_in: int, generator: torch.Generator) -> torch.Tensor:
    """PyTorch's default ``nn.Linear`` initialisation, U(-1/sqrt(fan_in), 1/sqrt(fan_in)), drawn
    from ``generator`` instead of the global one."""
    bound = 1.0 / math.sqrt(fan_in)
    with torch.no_grad():
        return t.uniform_(-bound, bound, generator=generator)


def linear_stack(sizes: Sequence[int], generator: torch.Generator) -> nn.Sequential:
    """Linear layers of ``sizes`` with in-place ReLU between them, initialised from ``generator``."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        lin = torch.nn.utils.skip_init(nn.Linear, sizes[i], sizes[i + 1])  # no draw from the global RNG
        uniform_(lin.weight, sizes[i], generator)
        uniform_(lin.bias, sizes[i], generator)
        layers.append(lin)
        if i < len(sizes) - 2:
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def linears(net: nn.Sequential) -> list[nn.Linear]:
    return [m for m in net if isinstance(m, nn.Linear)]


def linear_forward(layers: Sequence[nn.Linear], x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """x (B, in) -> output (B, out) and the input of every layer (for ``linear_backward``)."""
    acts = [x]
    h = x
    for i, lin in enumerate(layers):
        h = torch.addmm(lin.bias, h, lin.weight.t())
        if i < len(layers) - 1:
            h = h.relu_()
            acts.append(h)
    return h, acts


def linear_backward(layers: Sequence[nn.Linear], acts: Sequence[torch.Tensor], g: torch.Tensor) -> list[torch.Tensor]:
    """Gradients of weight0, bias0, weight1, ... (the module's parameter order) from ``g``, the
    gradient of the output (B, out)."""
    grads: list[torch.Tensor] = []
    for i in reversed(range(len(layers))):
        grads.append(g.sum(0))
        grads.append(g.t().mm(acts[i]))
        if i > 0:
            g = ops.threshold_backward(g.mm(layers[i].weight), acts[i], 0.0)
    grads.reverse()
    return grads


class StackedMLP(nn.Module):
    """``n`` MLPs ``sizes[0] -> ... -> sizes[-1]`` as one module. (B, in) or (n, B, in) -> (n, B, out)."""

    def __init__(self, sizes: Sequence[int], generator: torch.Generator, n: int):
        super().__init__()
        self.n, self.n_layers = n, len(sizes) - 1
        for i in range(self.n_layers):
            fan_in = sizes[i]
            w = torch.empty(n, sizes[i + 1], fan_in)  # drawn as (out, in) like nn.Linear, stored transposed
            b = torch.empty(n, 1, sizes[i + 1])
            for k in range(n):  # network k's layer drawn as nn.Linear would draw it
                uniform_(w[k], fan_in, generator)
                uniform_(b[k], fan_in, generator)
            self.register_parameter(f"weight{i}", nn.Parameter(w.transpose(1, 2).contiguous()))
            self.register_parameter(f"bias{i}", nn.Parameter(b))

    def layer(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        return getattr(self, f"weight{i}"), getattr(self, f"bias{i}")

    def _input(self, x: torch.Tensor) -> torch.Tensor:
        return x.expand(self.n, *x.shape) if x.ndim == 2 else x

    def stacked(self, x: torch.Tensor, detach_weights: bool = False) -> torch.Tensor:
        """(n, B, out). ``detach_weights``: autograd sees the weights as constants."""
        h = self._input(x)
        for i in range(self.n_layers):
            w, b = self.layer(i)
            if detach_weights:
                w, b = w.detach(), b.detach()
            h = torch.baddbmm(b, h, w)
            if i < self.n_layers - 1:
                h = h.relu_()
        return h

    def forward_cached(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """(n, B, out) and the input of every layer, for ``backward``."""
        acts = [self._input(x)]
        h = acts[0]
        for i in range(self.n_layers):
            w, b = self.layer(i)
            h = torch.baddbmm(b, h, w)
            if i < self.n_layers - 1:
                h = h.relu_()
                acts.append(h)
        return h, acts

    def backward(self, acts: Sequence[torch.Tensor], g: torch.Tensor, weight_grads: bool = True,
                 input_grad: bool = False) -> tuple[list[torch.Tensor], torch.Tensor | None]:
        """From ``g`` (n, B, out), the gradient of the outputs: the parameters' gradients (weight0,
        bias0, ...; empty if not ``weight_grads``) and the inputs' (n, B, in) if ``input_grad``."""
        grads: list[torch.Tensor] = []
        for i in reversed(range(self.n_layers)):
            w, _ = self.layer(i)
            if weight_grads:
                grads.append(g.sum(1, keepdim=True))
                grads.append(torch.bmm(acts[i].transpose(1, 2), g))
            if i > 0:
                g = ops.threshold_backward(torch.bmm(g, w.transpose(1, 2)), acts[i], 0.0)
            elif input_grad:
                return grads[::-1], torch.bmm(g, w.transpose(1, 2))
        return grads[::-1], None


def fused_adam(opt: torch.optim.Adam, grads: Sequence[Sequence[torch.Tensor]]) -> None:
    """One step of ``opt`` with the given gradients, one list per parameter group in the group's
    order: PyTorch's fused Adam kernel (``ops.fused_adam_``) on the optimiser's own state, created as
    ``torch.optim.Adam`` creates it, so ``opt.state_dict()`` and every reader of the state see a plain
    Adam. The same arithmetic as ``opt.step()`` with ``fused=True``, without its per-call bookkeeping
    (with ``opt.step()``'s default arithmetic where this PyTorch has no fused kernel)."""
    for group, group_grads in zip(opt.param_groups, grads):
        params = group["params"]
        states = []
        for p in params:
            state = opt.state[p]
            if not state:
                state["step"] = torch.zeros((), dtype=torch.float32)
                state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            states.append(state)
        steps = [st["step"] for st in states]
        ops.foreach_add_(steps, 1)
        beta1, beta2 = group["betas"]
        ops.fused_adam_(params, list(group_grads), [st["exp_avg"] for st in states], [st["exp_avg_sq"] for st in states],
                        steps, lr=group["lr"], beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"],
                        eps=group["eps"])
