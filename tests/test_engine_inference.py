"""The integral-mode inference path (plain-tensor `Block.primal`, fused Linear+activation)
against the jet path it replaces."""

from __future__ import annotations

import pytest
import torch

from autoint_cli.engine import IntegralNetwork, Jet, evaluate, mlp
from autoint_cli.render.field import FieldConfig, FieldRenderOptions, RadianceField, Rays
from autoint_cli.render.samplers.network import PaperConfig
from autoint_cli.render.samplers.uniform import UniformConfig


def field_net(activation="swish"):
    cfg = FieldConfig(width=32, layers=4, activation=activation, sampler=UniformConfig())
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
    field = RadianceField(
        FieldConfig(n_sections=6, width=32, layers=4, sampler=PaperConfig(width=16))
    )
    n = 40
    d = torch.nn.functional.normalize(torch.randn(n, 3) + torch.tensor([0, 0, 3.0]), dim=-1)
    rays = Rays(torch.randn(n, 3) * 0.1, d, torch.full((n,), 2.0), torch.full((n,), 6.0),
                torch.zeros(n, 6))  # fmt: skip
    with torch.no_grad():
        fast = field.render_integral(
            rays, torch.ones(3), FieldRenderOptions(early_stop=1e-3, stop_group=2)
        )
    slow = field.render_integral(
        rays, torch.ones(3), FieldRenderOptions(early_stop=1e-3, stop_group=2)
    )
    for key in ("rgb", "acc", "depth"):
        torch.testing.assert_close(fast[key], slow[key].detach(), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("include_input", [True, False])
@pytest.mark.parametrize("normalize", [True, False])
def test_blocked_encoding_with_blocked_weight_is_the_same_linear_map(include_input, normalize):
    from autoint_cli.engine import PositionalEncoding

    pe = PositionalEncoding(3, 5, normalize=normalize, include_input=include_input)
    x = 4 * torch.randn(20, 7, 3, dtype=torch.float64)
    w = torch.randn(9, pe.out_features, dtype=torch.float64)
    torch.testing.assert_close(
        pe.primal_blocked(x) @ pe.to_blocked(w).t(), pe.primal(x) @ w.t(), rtol=1e-12, atol=1e-12
    )
    if not normalize:  # then the blocked weight is a column permutation of w, exactly
        blocked = pe.to_blocked(w)
        assert torch.equal(blocked.sort(dim=1).values, w.sort(dim=1).values)


def test_orientation_once_per_ray_matches_the_network():
    """The fp32 inference path computes the orientation code's share of the first layer once
    per ray; Φ must equal the plain network at every post (different rays, different ω)."""
    torch.manual_seed(3)
    field = RadianceField(FieldConfig(width=32, layers=4, sampler=UniformConfig())).double()
    n, posts = 12, 9
    cond = torch.randn(n, 1, 12, dtype=torch.float64).expand(n, posts, 12)
    t = torch.rand(n, posts, 1, dtype=torch.float64) * 4 + 2
    x = torch.cat([t, cond], -1)
    for net in field.nets:
        with torch.inference_mode():
            torch.testing.assert_close(
                net.phi_inference(x), jet_path(net, x), rtol=1e-12, atol=1e-12
            )


def test_flops_per_ray_counts_the_orientation_share_once_per_ray_and_group():
    from autoint_cli.render.model import linear_flops

    cfg = FieldConfig(n_sections=8, width=32, layers=4, sampler=UniformConfig())
    field = RadianceField(cfg)
    nominal = 9 * sum(linear_flops(net) for net in field.nets)
    orient = 2 * 6 * (1 + 2 * cfg.orientation_bands) * cfg.width  # FLOPs of ω's columns
    assert field.flops_per_ray(FieldRenderOptions(dtype=torch.float64)) == nominal  # every post
    assert field.flops_per_ray(FieldRenderOptions()) == nominal - 2 * orient * (9 - 1)  # once a ray
    grouped = FieldRenderOptions(early_stop=1e-4, stop_group=4)  # two groups of posts → twice
    assert field.flops_per_ray(grouped) == nominal - 2 * orient * (9 - 2)
