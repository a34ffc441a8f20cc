"""The memory-lean autograd Functions: fused Activation→Linear and compiled kernels."""

import torch

from autoint_cli.engine import IntegralNetwork, mlp
from autoint_cli.engine.blocks import Activation, Linear, Sequential
from autoint_cli.engine.ops import set_compiled_kernels


def param_grads(net, x, dims):
    net.zero_grad()
    out = net.grad(x, dims)
    out.pow(2).sum().backward()
    return out.detach(), [p.grad.clone() for p in net.parameters()]


def test_fused_activation_linear_equals_unfused():
    torch.manual_seed(0)
    fused = IntegralNetwork(mlp(3, 2, width=8, layers=3, activation="tanh"), 3).double()
    # The same layers, but each Activation wrapped so Sequential cannot fuse it with the Linear.
    blocks = list(fused.body.blocks)
    unfused = IntegralNetwork(
        Sequential(*[Sequential(b) if isinstance(b, Activation) else b for b in blocks]), 3
    ).double()
    x = torch.randn(10, 3, dtype=torch.float64)
    for dims in [(0,), (0, 2)]:
        a, ga = param_grads(fused, x, dims)
        b, gb = param_grads(unfused, x, dims)
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)
        for u, v in zip(ga, gb, strict=True):
            torch.testing.assert_close(u, v, rtol=1e-12, atol=1e-12)


def test_compiled_kernels_match_eager():
    torch.manual_seed(0)
    net = IntegralNetwork(mlp(4, 1, width=16, layers=3, activation="swish"), 4)
    x = torch.randn(33, 4)
    eager = param_grads(net, x, (1,))
    set_compiled_kernels(net, True)
    try:
        compiled = param_grads(net, x, (1,))
        compiled_other_shape = net.grad(torch.randn(7, 4), (1,))  # dynamic shapes: no failure
    finally:
        set_compiled_kernels(net, False)
    torch.testing.assert_close(compiled[0], eager[0], rtol=1e-5, atol=1e-6)
    for u, v in zip(compiled[1], eager[1], strict=True):
        torch.testing.assert_close(u, v, rtol=1e-4, atol=1e-6)
    assert compiled_other_shape.shape == (7, 1)


def test_linear_bias_only_on_primal():
    lin = Linear(2, 3)
    net = IntegralNetwork(lin, 2)
    x = torch.randn(5, 2)
    torch.testing.assert_close(net.grad(x, 0), lin.weight[:, 0].expand(5, 3))


def test_swish_jet1_fast_path_matches_generic_formulas():
    from autoint_cli.engine.functions import Swish
    from autoint_cli.engine.ops import elementwise_streams

    fn = Swish()
    z = torch.randn(2, 50, 7, dtype=torch.float64, requires_grad=True)
    g = torch.randn(2, 50, 7, dtype=torch.float64)
    out = torch.empty_like(z)
    fn.jet1_forward(z.detach(), out)
    ref = elementwise_streams(fn, z, (0, 1))
    torch.testing.assert_close(out, ref.detach(), rtol=1e-13, atol=1e-13)
    gz, a = torch.empty_like(out), torch.empty_like(out)
    fn.jet1_backward(z.detach(), g, gz, a)
    (gref,) = torch.autograd.grad(ref, z, g)
    torch.testing.assert_close(gz, gref, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(a, ref.detach(), rtol=1e-13, atol=1e-13)


def test_compiled_kernels_float64_match_autograd_double_backward():
    """The compiled path (activation streams apart, weight gradient summed over streams)
    against the direct implementation: ∂Φ/∂x by autograd with create_graph, then backward."""
    torch.manual_seed(1)
    net = IntegralNetwork(mlp(3, 2, width=12, layers=4, activation="swish"), 3).double()
    x = torch.randn(21, 3, dtype=torch.float64)
    set_compiled_kernels(net, True)
    try:
        out, grads = param_grads(net, x, (0,))
    finally:
        set_compiled_kernels(net, False)
    net.zero_grad()
    xr = x.clone().requires_grad_(True)
    phi = net(xr)
    ref = torch.stack(
        [torch.autograd.grad(phi[:, j].sum(), xr, create_graph=True)[0][:, 0] for j in range(2)],
        -1,
    )
    ref.pow(2).sum().backward()
    torch.testing.assert_close(out, ref.detach(), rtol=1e-12, atol=1e-12)
    for p, g in zip(net.parameters(), grads, strict=True):
        ref_g = torch.zeros_like(p) if p.grad is None else p.grad  # the last bias: no effect
        torch.testing.assert_close(g, ref_g, rtol=1e-10, atol=1e-12)


def test_compiled_kernels_under_bf16_autocast_match_eager_bf16():
    torch.manual_seed(2)
    net = IntegralNetwork(mlp(4, 1, width=32, layers=3, activation="swish"), 4)
    x = torch.randn(64, 4)

    def run():
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return param_grads(net, x, (0,))

    eager = run()
    set_compiled_kernels(net, True)
    try:
        compiled = run()
    finally:
        set_compiled_kernels(net, False)

    # both round to bf16 at the same places; only the order of float32 operations differs, so
    # single elements may differ by a bf16 step: compare relative L2 errors
    def rel(u, v):  # 0 for two zero tensors (the last bias: no effect on ∂Φ/∂x)
        return ((u.float() - v.float()).norm() / v.float().norm().clamp_min(1e-30)).item()

    assert rel(compiled[0], eager[0]) < 5e-3
    for u, v in zip(compiled[1], eager[1], strict=True):
        assert rel(u, v) < 2e-2


def test_a_failing_compile_falls_back_to_eager_kernels_with_a_warning(monkeypatch):
    import pytest

    from autoint_cli.engine import ops

    def broken_compile(fn, **kwargs):  # as Inductor fails on a machine without a C++ compiler
        def run(*args):
            raise RuntimeError("no C++ compiler found\nmore detail")

        return run

    torch.manual_seed(0)
    net = IntegralNetwork(mlp(4, 1, width=16, layers=3, activation="swish"), 4)  # fresh kernels
    x = torch.randn(9, 4)
    eager = param_grads(net, x, (1,))
    monkeypatch.setattr(torch, "compile", broken_compile)
    set_compiled_kernels(net, True)
    try:
        with pytest.warns(UserWarning, match="no C\\+\\+ compiler found\\); using the eager"):
            fallen = param_grads(net, x, (1,))
        assert ops._COMPILE_FAILED  # never tried again in this process
    finally:
        set_compiled_kernels(net, False)
        ops._COMPILE_FAILED.clear()
    torch.testing.assert_close(fallen[0], eager[0], rtol=0, atol=0)
    for u, v in zip(fallen[1], eager[1], strict=True):
        torch.testing.assert_close(u, v, rtol=0, atol=0)
