"""prefdata.rl.ops: every private kernel and its public form agree on the same inputs, and with every
name bound to its public form the SAC and IQL updates (the equality tests of tests/test_sac.py and
tests/test_iql.py, run again) and the reward model's step still equal their references written with
autograd."""

import pytest
import torch

from prefdata.rl import ops
from tests import test_iql, test_sac


def both(name):
    """(private kernel, public form) of one operation. The pinned PyTorch (pyproject.toml) has every
    kernel: a missing one would mean the fast path is lost on this build, a failure, not a skip."""
    assert name in ops.PRIVATE, f"this PyTorch has no private kernel for {name}: the models run on its public form"
    assert getattr(ops, name) is ops.PRIVATE[name]
    return ops.PRIVATE[name], ops.PUBLIC[name]


def test_a_kernel_that_is_missing_or_fails_its_trial_is_not_bound():
    """The probe's refusals, where a PyTorch build lacks a kernel or changed it: the public form is used."""
    def broken(op):
        raise RuntimeError("changed signature")

    assert ops._probe(lambda: torch.ops.aten.no_such_kernel_anywhere, lambda op: op()) is None
    assert ops._probe(lambda: torch.ops.aten.tanh_backward, broken) is None
    assert ops._probe(lambda: torch.ops.aten.tanh_backward, lambda op: op(torch.ones(2), torch.zeros(2))) is not None


def draws(*shapes, seed=0):
    g = torch.Generator().manual_seed(seed)
    return [torch.randn(s, generator=g) for s in shapes]


@pytest.fixture
def public_ops():
    ops.use_private(False)
    try:
        yield
    finally:
        ops.use_private()


def test_every_operation_is_bound_to_its_private_kernel_where_found_and_to_its_public_form_when_forced(public_ops):
    assert all(getattr(ops, name) is public for name, public in ops.PUBLIC.items())
    ops.use_private()
    assert all(getattr(ops, name) is ops.PRIVATE.get(name, public) for name, public in ops.PUBLIC.items())


def test_threshold_backward():
    private, public = both("threshold_backward")
    g, x = draws((64, 33), (64, 33))
    x[0, :3] = torch.tensor([0.0, float("nan"), -0.0])
    for inputs in ((g, x.relu(), 0.0), (g, x, 0.0), (g, x, 0.5)):
        assert torch.equal(private(*inputs), public(*inputs))
    assert torch.equal(private(g, x, 0.0)[0, :3], public(g, x, 0.0)[0, :3])


def test_tanh_backward():
    private, public = both("tanh_backward")
    for shape in ((7,), (640, 1), (129, 33)):
        g, x = draws(shape, shape, seed=len(shape))
        y = torch.tanh(2 * x)
        assert torch.equal(private(g, y), public(g, y))


def test_leaky_relu_backward():
    private, public = both("leaky_relu_backward")
    g, x = draws((640, 32), (640, 32))
    assert torch.equal(private(g, x, 0.01, False), public(g, x, 0.01, False))
    out = torch.nn.functional.leaky_relu(x, 0.01)
    assert torch.equal(private(g, out, 0.01, True), public(g, out, 0.01, True))


def test_foreach_lerp_and_add_():
    private, public = both("foreach_lerp_")
    tensors = draws((16, 5), (16,), (2, 1, 16))
    ends = draws((16, 5), (16,), (2, 1, 16), seed=1)
    a, b = [t.clone() for t in tensors], [t.clone() for t in tensors]
    private(a, ends, 0.005)
    public(b, ends, 0.005)
    assert all(torch.equal(x, y) for x, y in zip(a, b))
    private, public = both("foreach_add_")
    steps_a, steps_b = [torch.zeros(()) for _ in range(3)], [torch.zeros(()) for _ in range(3)]
    for _ in range(3):
        private(steps_a, 1)
        public(steps_b, 1)
    assert all(torch.equal(x, y) and float(x) == 3.0 for x, y in zip(steps_a, steps_b))


@pytest.mark.parametrize("weight_decay", [0.0, 0.01])
def test_adam_public_form_is_torch_adam_and_the_fused_kernel_agrees_to_rounding(weight_decay):
    private, public = both("fused_adam_")
    shapes = [(16, 5), (16,), ()]
    start = draws(*shapes)
    grads = [draws(*shapes, seed=1 + k) for k in range(5)]
    plain = [p.clone().requires_grad_(True) for p in start]
    opt = torch.optim.Adam(plain, lr=1e-3, weight_decay=weight_decay, foreach=False)
    runs = []
    for step in (private, public):
        params = [p.clone() for p in start]
        exp_avgs, exp_avg_sqs = [torch.zeros_like(p) for p in start], [torch.zeros_like(p) for p in start]
        steps = [torch.zeros(()) for _ in start]
        for g in grads:
            for s in steps:
                s.add_(1)
            step(params, g, exp_avgs, exp_avg_sqs, steps, lr=1e-3, beta1=0.9, beta2=0.999, weight_decay=weight_decay,
                 eps=1e-8)
        runs.append((params, exp_avgs, exp_avg_sqs))
    for g in grads:
        for p, grad in zip(plain, g):
            p.grad = grad.clone()
        opt.step()
    (fused, fused_m, fused_v), (public_p, public_m, public_v) = runs
    # The public form is torch.optim.Adam's default CPU update, operation for operation.
    for p, m, v, ref in zip(public_p, public_m, public_v, plain):
        assert torch.equal(p, ref.detach())
        assert torch.equal(m, opt.state[ref]["exp_avg"]) and torch.equal(v, opt.state[ref]["exp_avg_sq"])
    # The fused kernel computes the bias corrections and the blend in another order: last bits only.
    for a, b in zip(fused + fused_m + fused_v, public_p + public_m + public_v):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-9)


def test_linear_leaky_relu():
    private, public = both("linear_leaky_relu")
    x, w, b = draws((640, 30), (30, 64), (1, 64))
    w /= 6
    # oneDNN and addmm may sum in another order on some CPUs (docs/reward_learning.md): last bits.
    torch.testing.assert_close(private(x, w, b, 0.01), public(x, w, b, 0.01), rtol=0, atol=1e-6)
    # oneDNN's kernel is float32 only: other dtypes take the public form.
    assert torch.equal(private(x.double(), w.double(), b.double(), 0.01), public(x.double(), w.double(), b.double(), 0.01))


def test_sac_update_on_public_forms_matches_the_reference(public_ops):
    test_sac.test_update_matches_the_reference_sac_losses()


def test_iql_update_on_public_forms_matches_the_reference(public_ops):
    test_iql.test_update_matches_iql_written_with_autograd()


def test_reward_step_on_public_forms_equals_autograd_bit_for_bit(public_ops):
    """The written-out member backward on the public forms: the fused layer becomes addmm and
    LeakyReLU, the backward kernels their element-wise forms, and output and gradients stay autograd's."""
    from reward_learning.model import RewardEnsemble

    model = RewardEnsemble(30, 32, 2, 3)
    model.reset_parameters(torch.Generator().manual_seed(1))
    x, target = draws((640, 30), (640,))
    results = []
    for member in (model.member, model.reference_member):
        model.zero_grad(set_to_none=True)
        outs = [member(m, x) for m in range(model.members)]
        sum(((o - target) ** 2).mean() for o in outs).backward()
        results.append(([o.detach() for o in outs], [p.grad.clone() for p in model.parameters()]))
    (out_a, grad_a), (out_b, grad_b) = results
    assert all(torch.equal(a, b) for a, b in zip(out_a, out_b))
    assert all(torch.equal(a, b) for a, b in zip(grad_a, grad_b))
