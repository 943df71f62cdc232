"""Every private PyTorch operation the models call, behind one door.

The hand-written gradients and optimiser steps (``prefdata.rl.nets``, ``prefdata.rl.agent``,
``prefdata.rl.iql``, ``reward_learning.model``) run on kernels PyTorch does not promise to keep:
autograd's own backward kernels (``torch.ops.aten.*_backward``), the ``torch._foreach_*`` loops, the
fused Adam kernel and oneDNN's fused linear + activation. Each is probed once, at import, on a tiny
input. Where it is missing or fails, its name here is bound to a public equivalent instead: the same
arithmetic written with documented tensor operations, so a PyTorch release that drops a kernel makes
a step slower, not different (bit for bit for the element-wise ones and the loops; Adam to rounding,
as ``torch.optim.Adam``'s own single-tensor and fused paths differ).

The names are bound once, so a caller reaches a private kernel through one module attribute and
nothing else. ``use_private(False)`` binds every name to its public form, and ``use_private()``
binds them back (tests/test_ops.py runs both). Nothing here imports beyond torch and the standard
library.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import Tensor
from torch.nn import functional as F

threshold_backward: Callable[[Tensor, Tensor, float], Tensor]
"""``threshold_backward(grad, x, threshold)``: ``grad`` where ``x > threshold``, else 0 (ReLU's
backward with threshold 0, ``x`` the ReLU's input or output)."""
tanh_backward: Callable[[Tensor, Tensor], Tensor]
"""``tanh_backward(grad, y)``: ``grad * (1 - y^2)``, the gradient through ``y = tanh(x)``."""
leaky_relu_backward: Callable[[Tensor, Tensor, float, bool], Tensor]
"""``leaky_relu_backward(grad, x, negative_slope, x_is_result)``: ``grad`` where ``x > 0``, else
``grad * negative_slope``; ``x`` the LeakyReLU's input, or its output if ``x_is_result``."""
foreach_lerp_: Callable[[Sequence[Tensor], Sequence[Tensor], float], None]
"""``foreach_lerp_(tensors, ends, weight)``: ``t.lerp_(end, weight)`` for every pair, in place."""
foreach_add_: Callable[[Sequence[Tensor], float], None]
"""``foreach_add_(tensors, value)``: ``t.add_(value)`` for every tensor, in place."""
fused_adam_: Callable[..., None]
"""``fused_adam_(params, grads, exp_avgs, exp_avg_sqs, steps, *, lr, beta1, beta2, weight_decay,
eps)``, lists of tensors: one Adam step (no amsgrad, minimising) of every parameter in place, with
step counts already incremented for this step, on the moments ``torch.optim.Adam`` keeps."""
linear_leaky_relu: Callable[[Tensor, Tensor, Tensor, float], Tensor]
"""``linear_leaky_relu(x, w, b, negative_slope)``: ``leaky_relu(x @ w + b)``, x (R, in), w (in,
out), b (1, out); oneDNN's kernel, one pass over the output, for float32 on CPU."""


def _threshold_backward(grad: Tensor, x: Tensor, threshold: float) -> Tensor:
    # x <= threshold rather than x > threshold: a NaN in x passes grad through, as the kernel does.
    return torch.where(x <= threshold, 0.0, grad)


def _tanh_backward(grad: Tensor, y: Tensor) -> Tensor:
    # 1 - y * y as one addcmul: its kernel is built like tanh_backward's, so the two fuse the
    # multiply-add (one rounding) or not alike; a product and a difference round twice, a last bit
    # apart wherever the CPU fuses.
    return grad * torch.addcmul(y.new_ones(()), y, y, value=-1)


def _leaky_relu_backward(grad: Tensor, x: Tensor, negative_slope: float, x_is_result: bool) -> Tensor:
    # A positive slope keeps the sign, so the output selects like the input (x_is_result changes nothing).
    return torch.where(x > 0, grad, grad * negative_slope)


def _foreach_lerp_(tensors: Sequence[Tensor], ends: Sequence[Tensor], weight: float) -> None:
    for t, end in zip(tensors, ends):
        t.lerp_(end, weight)


def _foreach_add_(tensors: Sequence[Tensor], value: float) -> None:
    for t in tensors:
        t.add_(value)


@torch.no_grad()
def _adam_(params: Sequence[Tensor], grads: Sequence[Tensor], exp_avgs: Sequence[Tensor], exp_avg_sqs: Sequence[Tensor],
           steps: Sequence[Tensor], *, lr: float, beta1: float, beta2: float, weight_decay: float, eps: float) -> None:
    """``torch.optim.Adam``'s single-tensor update (its default on CPU), operation for operation."""
    for p, g, m, v, step_t in zip(params, grads, exp_avgs, exp_avg_sqs, steps):
        if weight_decay != 0:
            g = g.add(p, alpha=weight_decay)
        m.lerp_(g, 1 - beta1)
        v.mul_(beta2).addcmul_(g, g, value=1 - beta2)
        step = step_t.item()
        step_size = lr / (1 - beta1**step)
        denom = (v.sqrt() / (1 - beta2**step) ** 0.5).add_(eps)
        p.addcdiv_(m, denom, value=-step_size)


def _fused_adam_private(params: list[Tensor], grads: list[Tensor], exp_avgs: list[Tensor], exp_avg_sqs: list[Tensor],
                        steps: list[Tensor], *, lr: float, beta1: float, beta2: float, weight_decay: float, eps: float) -> None:
    torch._fused_adam_(params, grads, exp_avgs, exp_avg_sqs, [], steps, amsgrad=False, lr=lr, beta1=beta1, beta2=beta2,
                       weight_decay=weight_decay, eps=eps, maximize=False)


def _linear_leaky_relu(x: Tensor, w: Tensor, b: Tensor, negative_slope: float) -> Tensor:
    return F.leaky_relu(torch.addmm(b, x, w), negative_slope)


def _linear_leaky_relu_onednn(x: Tensor, w: Tensor, b: Tensor, negative_slope: float) -> Tensor:
    if x.device.type == "cpu" and x.dtype == torch.float32:
        return torch.ops.mkldnn._linear_pointwise(x, w.t(), b.reshape(-1), "leaky_relu", [negative_slope], "")
    return _linear_leaky_relu(x, w, b, negative_slope)


def _adam_trial(op: Callable[..., None]) -> None:
    p, g = torch.ones(2), torch.full((2,), 0.5)
    op([p], [g], [torch.zeros(2)], [torch.zeros(2)], [torch.ones(())], lr=0.1, beta1=0.9, beta2=0.999, weight_decay=0.0,
       eps=1e-8)


def _onednn_trial(op: Callable[..., Tensor]) -> None:
    if not torch.backends.mkldnn.is_available():
        raise RuntimeError("oneDNN is not in this build")
    op(torch.ones(1, 2), torch.ones(2, 3), torch.zeros(1, 3), 0.01)


# name: (the private kernel, found when called; a trial run of it on a tiny input; the public form)
_OPERATIONS: dict[str, tuple[Callable[[], Callable[..., Any]], Callable[[Callable[..., Any]], object], Callable[..., Any]]] = {
    "threshold_backward": (lambda: torch.ops.aten.threshold_backward,
                           lambda op: op(torch.ones(2), torch.tensor([-1.0, 1.0]), 0.0), _threshold_backward),
    "tanh_backward": (lambda: torch.ops.aten.tanh_backward, lambda op: op(torch.ones(2), torch.zeros(2)), _tanh_backward),
    "leaky_relu_backward": (lambda: torch.ops.aten.leaky_relu_backward,
                            lambda op: op(torch.ones(2), torch.tensor([-1.0, 1.0]), 0.01, True), _leaky_relu_backward),
    "foreach_lerp_": (lambda: torch._foreach_lerp_, lambda op: op([torch.zeros(2)], [torch.ones(2)], 0.5), _foreach_lerp_),
    "foreach_add_": (lambda: torch._foreach_add_, lambda op: op([torch.zeros(())], 1), _foreach_add_),
    "fused_adam_": (lambda: _fused_adam_private, _adam_trial, _adam_),
    "linear_leaky_relu": (lambda: _linear_leaky_relu_onednn, _onednn_trial, _linear_leaky_relu),
}


def _probe(find: Callable[[], Callable[..., Any]], trial: Callable[[Callable[..., Any]], object]) -> Callable[..., Any] | None:
    try:
        op = find()
        trial(op)
    except Exception:  # whatever a missing or changed kernel raises (AttributeError, RuntimeError, TypeError, ...)
        return None
    return op


PRIVATE: dict[str, Callable[..., Any]] = {
    name: op for name, (find, trial, _) in _OPERATIONS.items() if (op := _probe(find, trial)) is not None}
"""The private kernels this PyTorch build has and runs, by the name this module binds them to."""
PUBLIC: dict[str, Callable[..., Any]] = {name: public for name, (_, _, public) in _OPERATIONS.items()}
"""The public equivalent of every operation, by name."""


def use_private(enabled: bool = True) -> None:
    """Bind every operation to its private kernel where ``PRIVATE`` has it (``enabled``), or every
    one to its public form (not ``enabled``). Callers look the names up in this module on each call,
    so the change reaches them all."""
    for name, public in PUBLIC.items():
        globals()[name] = PRIVATE.get(name, public) if enabled else public


use_private()
