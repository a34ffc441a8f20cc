"""The integral-mode inference path (plain-tensor `Block.primal`, fused Linear+activation)
against the jet path it replaces."""

from __future__ import annotations

import pytest
import torch

from autoint_cli.engine import IntegralNetwork, Jet, evaluate, mlp
from autoint_cli.render.field import FieldConfig, RadianceField, Rays


def field_net(activation="swish"):
    cfg = FieldConfig(width=32, layers=4, activation=activation, use_sampler=False)
    return RadianceField(cfg).nets[0]


def jet_path(net, x):
    return net.body(Jet.constant(x)).primal


@pytest.mark.parametrize("activation", ["swish", "relu", "tanh", "sine"])
def test_primal_matches_jet_path(activation):
    net = field_net(activation)
    x = torch.randn(300, 13)
    with torch.no_grad():  # fp32, fused kernels where available
        torch.testing.assert_close(net(x), jet_path(net, x), rtol=1e-5, atol=1e-5)
        x64 = x.double()  # float64 bounds: the very same operations, bit for bit
        assert torch.equal(evaluate(net, x64, torch.float64), jet_path(net.double(), x64))


def test_primal_autograd_matches_jet_path():
    net = IntegralNetwork(mlp(3, 2, 16, 3, "swish", skips=(1,)), 3)
    x = torch.randn(50, 3, requires_grad=True)
    g1 = torch.autograd.grad(net(x).sum(), [x, *net.parameters()])
    g2 = torch.autograd.grad(jet_path(net, x).sum(), [x, *net.parameters()])
    for a, b in zip(g1, g2, strict=True):
        torch.testing.assert_close(a, b)


def test_integral_render_inference_matches_autograd_path():
    torch.manual_seed(1)
    field = RadianceField(FieldConfig(n_sections=6, width=32, layers=4, sampler_width=16))
    n = 40
    d = torch.nn.functional.normalize(torch.randn(n, 3) + torch.tensor([0, 0, 3.0]), dim=-1)
    rays = Rays(torch.randn(n, 3) * 0.1, d, torch.full((n,), 2.0), torch.full((n,), 6.0),
                torch.zeros(n, 6))  # fmt: skip
    with torch.no_grad():
        fast = field.render_integral(rays, torch.ones(3), early_stop=1e-3, stop_group=2)
    slow = field.render_integral(rays, torch.ones(3), early_stop=1e-3, stop_group=2)
    for key in ("rgb", "acc", "depth"):
        torch.testing.assert_close(fast[key], slow[key].detach(), rtol=1e-4, atol=1e-5)
