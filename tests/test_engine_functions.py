"""Every activation's closed-form derivatives against torch.autograd, float64."""

import pytest
import torch

from autoint_cli.engine.functions import ACTIVATIONS, Cosine, Sine, make_activation


def autograd_derivatives(f, z, order):
    z = z.clone().requires_grad_(True)
    out = [f(z)]
    for _ in range(order):
        (g,) = torch.autograd.grad(out[-1].sum(), z, create_graph=True)
        out.append(g)
    return out


@pytest.mark.parametrize("name", sorted(ACTIVATIONS))
def test_derivatives_match_autograd(name):
    fn = make_activation(name)
    z = torch.randn(500, dtype=torch.float64) * 2
    if name == "relu":
        z = z[z.abs() > 1e-3]  # the kink has no derivative
    order = 2 if name == "relu" else 3
    ours = fn.derivatives(z, order)
    ref = autograd_derivatives(fn, z, order)
    for k in range(order + 1):
        torch.testing.assert_close(ours[k], ref[k], rtol=1e-12, atol=1e-12, msg=f"order {k}")


@pytest.mark.parametrize("cls", [Sine, Cosine])
def test_periodic_derivatives_high_order(cls):
    fn = cls(w0=3.0)
    z = torch.randn(200, dtype=torch.float64)
    ours, ref = fn.derivatives(z, 5), autograd_derivatives(fn, z, 5)
    for k in range(6):
        torch.testing.assert_close(ours[k], ref[k], rtol=1e-10, atol=1e-10)


def test_relu_derivative_is_a_step():
    z = torch.tensor([-2.0, -0.1, 0.1, 3.0])
    _, d1, d2 = make_activation("relu").derivatives(z, 2)
    assert d1.tolist() == [0.0, 0.0, 1.0, 1.0]
    assert d2.abs().sum() == 0


def test_order_beyond_implemented_is_an_error():
    with pytest.raises(ValueError, match="order 3"):
        make_activation("swish").derivatives(torch.zeros(1), 4)


def test_unknown_activation_names_the_choices():
    with pytest.raises(ValueError, match="swish"):
        make_activation("gelu")
