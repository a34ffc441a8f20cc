"""Every block's derivative streams (1st order and mixed 2nd/3rd) against nested autograd."""

import pytest
import torch

from autoint_cli.engine import (
    Activation,
    Concat,
    Identity,
    IntegralNetwork,
    Jet,
    Linear,
    PositionalEncoding,
    Product,
    Select,
    Sequential,
    Sum,
    mlp,
)

DIMS = [(0,), (2,), (0, 1), (1, 2), (0, 1, 2)]


def autograd_partial(net, x, dims):
    """∂ⁿΦ/∂x_dims by nested torch.autograd (the reference)."""
    x = x.clone().requires_grad_(True)
    out = net(x)
    cols = []
    for j in range(out.shape[-1]):
        y = out[..., j]
        for d in dims:
            (g,) = torch.autograd.grad(y.sum(), x, create_graph=True)
            y = g[..., d]
        cols.append(y)
    return torch.stack(cols, -1)


def check(body, d_in=3, dims_list=DIMS, batch=(9,)):
    net = IntegralNetwork(body, d_in).double()
    x = torch.randn(*batch, d_in, dtype=torch.float64)
    for dims in dims_list:
        ours = net.grad(x, dims)
        ref = autograd_partial(net, x, dims)
        torch.testing.assert_close(ours, ref, rtol=1e-10, atol=1e-11, msg=f"dims {dims}")


@pytest.mark.parametrize("act", ["swish", "sine", "softplus", "tanh", "sigmoid"])
def test_mlp_each_activation(act):
    check(mlp(3, 2, width=16, layers=4, activation=act, w0=3.0))


def test_relu_mlp_first_order():
    # ReLU networks are piecewise linear: their first derivative is exact, higher ones zero a.e.
    check(mlp(3, 2, width=16, layers=3, activation="relu"), dims_list=[(0,), (1,)])


@pytest.mark.parametrize("normalize", [True, False])
def test_positional_encoding(normalize):
    pe = PositionalEncoding(3, bands=4, normalize=normalize)
    assert pe.out_features == 27
    check(Sequential(pe, Linear(27, 2)))


def test_positional_encoding_layout():
    pe = PositionalEncoding(1, bands=2, normalize=True)
    x = torch.tensor([[0.3]])
    out = IntegralNetwork(pe, 1)(x)[0]
    expected = [
        0.3,
        torch.sin(torch.tensor(0.3)),
        torch.cos(torch.tensor(0.3)),
        torch.sin(torch.tensor(0.6)) / 2,
        torch.cos(torch.tensor(0.6)) / 2,
    ]
    torch.testing.assert_close(out, torch.tensor(expected))


def test_skip_connection():
    body = mlp(3, 1, width=8, layers=5, activation="swish", skips=(2, 4))
    assert sum(isinstance(m, Concat) for m in body.modules()) == 2
    check(body)


def test_sum_product_concat():
    a = Sequential(Linear(3, 4), Activation("tanh"))
    b = Sequential(Linear(3, 4), Activation("sine", w0=2.0))
    c = Sequential(Linear(3, 4), Activation("softplus"))
    body = Sequential(Concat(Sum(a, Linear(3, 4)), Product(b, c), Identity()), Linear(11, 2))
    check(body)


def test_masked_linear():
    """A mask holds weights at zero: outputs lose the masked inputs in Φ and every partial, the
    masked weights get no gradient, and the unmasked layer is untouched."""
    torch.manual_seed(0)
    mask = torch.tensor([[1.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    body = Sequential(Linear(3, 2, mask=mask), Activation("tanh"), Linear(2, 2))
    check(body)
    layer = Linear(3, 2, mask=mask).double()
    x = torch.randn(5, 3, dtype=torch.float64)
    moved = x.clone()
    moved[:, 1:] += 1.0
    jet = Jet.from_input(x, (0, 1))
    assert torch.equal(layer.primal(x)[:, 0], layer.primal(moved)[:, 0])  # row 0 reads x_0 only
    assert layer(jet).data[..., 0].abs().sum() > 0 and layer.weight[0, 1:].abs().max() == 0
    layer.primal(x).sum().backward()
    assert layer.weight.grad[0, 1:].abs().max() == 0 and layer.weight.grad[1].abs().min() > 0
    with pytest.raises(ValueError, match=r"mask must be \[2, 3\]"):
        Linear(3, 2, mask=torch.ones(3, 2))


def test_conditioning_inputs_have_no_tangent_streams():
    # Φ(t; o, d) with x = o + t d: ∂Φ/∂t = ∇Φ(x)·d; o and d carry no derivative streams.
    t, o, d = Select([0]), Select([1, 2, 3]), Select([4, 5, 6])
    point = Sum(o, Product(t, d))
    body = Sequential(point, PositionalEncoding(3, 3), mlp(21, 1, width=16, layers=3))
    x = torch.randn(11, 7, dtype=torch.float64)
    jet = point(Jet.from_input(x, (0,)))
    assert jet.masks == (0, 1)
    torch.testing.assert_close(jet.stream(1), x[:, 4:7])  # ∂x/∂t = d exactly
    assert o(Jet.from_input(x, (0,))).masks == (0,)
    check(body, d_in=7, dims_list=[(0,), (0, 1), (1, 4)])


def test_zero_partial_returns_zeros():
    net = IntegralNetwork(Linear(2, 1), 2)
    assert torch.equal(net.grad(torch.rand(5, 2), (0, 1)), torch.zeros(5, 1))


def test_leading_batch_dims():
    check(mlp(3, 2, width=8, layers=3), batch=(4, 5), dims_list=[(0,), (0, 2)])
