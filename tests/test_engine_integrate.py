"""Definite integrals against closed forms in 1-D, 2-D and 3-D, float32 and float64."""

import math

import pytest
import torch
from torch import nn

from autoint_cli.engine import IntegralNetwork, Sequential, box_corners, definite_integral, mlp
from autoint_cli.engine.blocks import Activation, Linear


def product_of_sines(d_in):
    """Φ(x) = ∏ sin(x_i), exactly representable: Linear(identity) → sine → (log-free) product.

    Built as exp(Σ log sin) would need more blocks; instead use the identity
    ∂ⁿ/∂x1..∂xn ∏ sin(x_i) = ∏ cos(x_i), so ∫_box ∏ cos = ∏ (sin b_i − sin a_i).
    """
    from autoint_cli.engine import Product, Select

    factors = [Sequential(Select([i]), Activation("sine", w0=1.0)) for i in range(d_in)]
    return IntegralNetwork(Product(*factors) if d_in > 1 else factors[0], d_in)


@pytest.mark.parametrize("n", [1, 2, 3])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_box_integrals_of_cosine_products(n, dtype):
    net = product_of_sines(n).to(dtype)
    a = torch.rand(50, n, dtype=dtype) * 2 - 1
    b = a + torch.rand(50, n, dtype=dtype) * 2
    est = definite_integral(net, a, b, dims=tuple(range(n)))[:, 0]
    true = torch.prod(torch.sin(b) - torch.sin(a), dim=-1)
    tol = 1e-12 if dtype == torch.float64 else 2e-6
    torch.testing.assert_close(est, true, rtol=tol, atol=tol)
    # the grad network is the integrand ∏ cos(x_i)
    torch.testing.assert_close(
        net.grad(a, tuple(range(n)))[:, 0], torch.cos(a).prod(-1), rtol=tol, atol=tol
    )


def test_conditioning_coordinates_come_from_a():
    # Φ(x, c) = c · x² / 2 → ∫_a^b c x dx = c (b² − a²) / 2 ; c is not integrated.
    class Phi(nn.Module):
        def forward(self, x):
            return (x[..., 1:2] * x[..., 0:1] ** 2) / 2

    a = torch.tensor([[1.0, 3.0]])
    b = torch.tensor([[2.0, 99.0]])  # b's conditioning value is ignored
    assert definite_integral(Phi(), a, b, dims=0).item() == pytest.approx(3 * (4 - 1) / 2)


def test_corner_signs():
    corners, signs = box_corners(torch.zeros(1, 2), torch.ones(1, 2), (0, 1))
    table = {tuple(c[0].tolist()): s.item() for c, s in zip(corners, signs)}
    assert table == {(0, 0): 1, (0, 1): -1, (1, 0): -1, (1, 1): 1}


def test_fitted_grad_network_integrates_a_known_function():
    """Fit ∂Φ/∂x to f = cos(3x) on [0, 2]; Φ(b) − Φ(a) must match sin(3b)/3 − sin(3a)/3."""
    torch.manual_seed(0)
    net = IntegralNetwork(mlp(1, 1, width=32, layers=3, activation="swish"), 1)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    for _ in range(600):
        x = torch.rand(128, 1) * 2
        loss = (net.grad(x, 0) - torch.cos(3 * x)).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    a, b = torch.rand(200, 1) * 2, torch.rand(200, 1) * 2
    with torch.no_grad():
        est = definite_integral(net, a, b, dtype=torch.float64)[:, 0]
    true = (torch.sin(3 * b) - torch.sin(3 * a))[:, 0].double() / 3
    untrained = IntegralNetwork(mlp(1, 1, width=32, layers=3), 1)
    with torch.no_grad():
        err0 = (definite_integral(untrained, a, b)[:, 0] - true).abs().mean()
    err = (est - true).abs().mean()
    assert err < 0.02 and err < err0 / 10


def test_float64_evaluation_removes_cancellation():
    """A narrow interval far from zero: float32 Φ(b) − Φ(a) loses digits that float64 keeps."""
    net = IntegralNetwork(Sequential(Linear(1, 1), Activation("swish")), 1)
    with torch.no_grad():
        net.body.blocks[0].weight.fill_(1.0)
        net.body.blocks[0].bias.fill_(0.0)
    a = torch.tensor([[1000.0]], dtype=torch.float64)
    b = a + 1e-3
    exact = 1e-3  # swish(x) = x to double precision here
    e32 = abs(definite_integral(net, a.float(), b.float()).item() - exact)
    e64 = abs(definite_integral(net, a, b, dtype=torch.float64).item() - exact)
    assert e64 < 1e-9 < e32
    assert math.isfinite(e32)
