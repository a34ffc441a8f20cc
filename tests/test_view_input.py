"""``field.view_input: colour``: the density sees the position alone, the colour the view too."""

import pytest
import torch

from autoint_cli.config import load_config
from autoint_cli.engine import Jet
from autoint_cli.errors import UserError
from autoint_cli.render.field import FieldConfig, FieldRenderOptions, RadianceField, Rays
from autoint_cli.render.field_networks import ColourViewNetwork, FieldNetwork
from autoint_cli.render.model import linear_flops
from autoint_cli.render.samplers.grid import GridConfig
from autoint_cli.render.samplers.uniform import UniformConfig

SMALL = dict(width=16, layers=3, position_bands=3, orientation_bands=2, sampler=UniformConfig())


def field(**kw) -> RadianceField:
    torch.manual_seed(0)
    return RadianceField(FieldConfig(**{**SMALL, **kw})).double()


def inputs(n=40, posts=7, seed=0) -> tuple[torch.Tensor, torch.Tensor]:
    """Inputs [n, posts, 13] of rays with random ω, and the same points with other ω."""
    g = torch.Generator().manual_seed(seed)
    t = 2 + 4 * torch.rand(n, posts, 1, generator=g, dtype=torch.float64)
    cond = torch.randn(n, 1, 12, generator=g, dtype=torch.float64).expand(n, posts, 12)
    x = torch.cat([t, cond], -1)
    other = x.clone()
    other[..., 7:] = torch.randn(n, 1, 6, generator=g, dtype=torch.float64)
    return x, other


@pytest.mark.parametrize("shared", [True, False])
@pytest.mark.parametrize("view_input", ["all", "colour"])
def test_density_sees_the_view_only_with_view_input_all(shared, view_input):
    f = field(shared_trunk=shared, view_input=view_input)
    x, other = inputs()
    for grad in (False, True):
        a, b = f._evaluate(x, grad), f._evaluate(other, grad)
        sigma_moved = (a[..., 0] - b[..., 0]).abs().max()
        colour_moved = (a[..., 1:] - b[..., 1:]).abs().max()
        assert colour_moved > 1e-4  # the view still reaches the colour
        if view_input == "colour":
            assert sigma_moved == 0  # exactly: no path from ω to σ
        else:
            assert sigma_moved > 1e-4


def test_layouts():
    shared = field(shared_trunk=True, view_input="colour")
    (net,) = shared.nets
    assert isinstance(net, ColourViewNetwork)
    assert net.to_heads.in_features == 16 and net.to_heads.out_features == 8  # h → [σ, z]
    assert net.view.in_features == 6 * (1 + 2 * 2) and net.view.bias is None  # enc(ω) → z
    assert net.view.effective_weight[0].abs().max() == 0  # σ's row masked off ω
    apart = field(shared_trunk=False, view_input="colour")
    assert [type(n) for n in apart.nets] == [FieldNetwork, FieldNetwork]
    assert not apart.nets[0].has_orientation and apart.nets[1].has_orientation
    # no view input at all: the setting changes nothing
    plain = field(shared_trunk=True, view_input="colour", orientation_bands=0)
    assert isinstance(plain.nets[0], FieldNetwork) and not plain.nets[0].has_orientation


def test_grad_network_is_the_derivative_of_the_integral_network():
    """∂Φ/∂t of the colour-head layout by the engine's jets against autograd, every output."""
    (net,) = field(shared_trunk=True, view_input="colour").nets
    x, _ = inputs(n=12, posts=5)
    x.requires_grad_(True)
    phi = net(x)
    autograd = torch.stack(
        [torch.autograd.grad(phi[..., k].sum(), x, retain_graph=True)[0][..., 0] for k in range(4)],
        -1,
    )
    torch.testing.assert_close(net.grad(x, (0,)), autograd, rtol=1e-10, atol=1e-12)


def test_inference_paths_match_the_network():
    """ω's share of the colour head once per ray, and the trunk-and-σ-head density pass."""
    (net,) = field(shared_trunk=True, view_input="colour").nets
    x, _ = inputs(n=9, posts=6, seed=2)
    with torch.inference_mode():
        plain = net.body(Jet.constant(x)).primal
        torch.testing.assert_close(net.phi_inference(x), plain, rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(net.density_inference(x), plain[..., 0], rtol=1e-12, atol=1e-12)


def test_flops_per_ray_counts_the_colour_heads_view_share_once_per_ray():
    f = field(shared_trunk=True, view_input="colour", n_sections=8)
    (net,) = f.nets
    nominal = 9 * linear_flops(net)
    orient = 2 * 6 * (1 + 2 * 2) * 8  # ω's share: enc(ω) → [σ, z] (width/2 outputs)
    assert f.flops_per_ray(FieldRenderOptions(dtype=torch.float64)) == nominal
    assert f.flops_per_ray(FieldRenderOptions()) == nominal - orient * (9 - 1)
    apart = field(shared_trunk=False, view_input="colour", n_sections=8)
    nominal = 9 * sum(linear_flops(n) for n in apart.nets)
    orient = 2 * 6 * (1 + 2 * 2) * 16  # the colour network's first layer only
    assert apart.flops_per_ray(FieldRenderOptions()) == nominal - orient * (9 - 1)


def test_trains_and_renders():
    """Every weight of the colour-head layout gets a gradient from the grad-mode render; the
    integral render of a grid sampler's field works through the σ-only density pass."""
    f = field(shared_trunk=True, view_input="colour", n_sections=4,
              sampler=GridConfig(resolution=4, warmup=0)).float()  # fmt: skip
    g = torch.Generator().manual_seed(0)
    n = 32
    o = torch.randn(n, 3, generator=g) * 0.1 + torch.tensor([0.0, 0.0, 4.0])
    d = torch.nn.functional.normalize(
        torch.randn(n, 3, generator=g) * 0.1 - torch.tensor([0, 0, 1.0]), dim=-1
    )
    rays = Rays(o, d, torch.full((n,), 2.0), torch.full((n,), 6.0), torch.randn(n, 6, generator=g))
    out = f.render_train(rays, torch.ones(3), g)
    out.rgb.sum().backward()
    (net,) = f.nets
    # the output layers' biases add a constant to Φ: no gradient reaches them through ∂Φ/∂t
    outputs = {id(net.colour_head.blocks[2].bias)}
    for name, p in net.named_parameters():
        moved = p.grad is not None and bool(p.grad.abs().sum() > 0)
        assert moved != (id(p) in outputs), name
    assert net.to_heads.bias.grad[0] == 0  # σ's bias: a constant in Φσ
    assert net.view.weight.grad[0].abs().max() == 0  # the masked weights stay at zero
    f.after_step()
    with torch.no_grad():
        rendered = f.render(rays, torch.ones(3))
    assert torch.isfinite(rendered.rgb).all() and rendered.rgb.shape == (n, 3)


def test_bad_settings_are_one_line_config_errors():
    with pytest.raises(UserError, match="key 'view_input': expected one of 'all', 'colour'"):
        load_config(FieldConfig, None, ["view_input=density"])
    with pytest.raises(UserError, match="key 'layers': must be ≥ 2"):
        load_config(FieldConfig, None, ["view_input=colour", "shared_trunk=true", "layers=1"])
