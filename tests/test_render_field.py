"""The AutoInt radiance field: integral/grad consistency and numerical stability."""

import pytest
import torch

from autoint_cli.engine import IntegralNetwork, Linear, Select, Sequential
from autoint_cli.render.field import (
    IN_FEATURES,
    FieldConfig,
    FieldRenderOptions,
    RadianceField,
    Rays,
)
from autoint_cli.render.samplers.network import PaperConfig
from autoint_cli.render.samplers.uniform import UniformConfig

SMALL = dict(
    width=32,
    layers=3,
    position_bands=4,
    orientation_bands=2,
    sampler=PaperConfig(width=32, layers=2),
)


def make_rays(n=64, near=2.0, far=6.0, seed=0):
    g = torch.Generator().manual_seed(seed)
    o = torch.randn(n, 3, generator=g) * 0.2 + torch.tensor([0.0, 0.0, 4.0])
    d = torch.nn.functional.normalize(
        torch.randn(n, 3, generator=g) * 0.2 + torch.tensor([0.0, 0.0, -1.0]), dim=-1
    )
    return Rays(o, d, torch.full((n,), near), torch.full((n,), far), torch.randn(n, 6, generator=g))


def field(**kw):
    torch.manual_seed(0)
    return RadianceField(FieldConfig(**{**SMALL, **kw}))


@pytest.mark.parametrize("shared", [False, True])
def test_grad_and_integral_rendering_agree(shared):
    """The AutoInt identity: the mean of ∂Φ/∂t over a section is ΔΦ/δ. With many samples per
    section, grad-mode rendering converges to integral-mode rendering."""
    f = field(n_sections=8, shared_trunk=shared, density_activation="softplus").double()
    # A few steps of training, so the density is not the random initialisation's.
    opt = torch.optim.Adam(f.parameters(), lr=1e-2)
    rays = make_rays().to(torch.float64)
    for _ in range(20):
        loss = (f.render_grad(rays, 1.0)["rgb"] - 0.3).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        integral = f.render_integral(rays, 1.0)
        grad = f.render_grad(rays, 1.0, samples_per_section=512, jitter=False)
        coarse = f.render_grad(rays, 1.0, samples_per_section=1, jitter=False)
    err = (grad["rgb"] - integral["rgb"]).abs().max()
    assert err < 2e-4
    assert err < (coarse["rgb"] - integral["rgb"]).abs().max() / 10  # not trivially equal
    torch.testing.assert_close(grad["acc"], integral["acc"], rtol=0, atol=1e-4)


def test_evaluations_per_ray():
    f = field(n_sections=8)
    out = f.render_integral(make_rays(4), 1.0)
    assert out["evals_per_ray"].item() == 2 * 9 + 1  # two integral nets at 9 posts + sampler
    shared = field(n_sections=8, shared_trunk=True, sampler=UniformConfig())
    assert shared.render_integral(make_rays(4), 1.0)["evals_per_ray"].item() == 9


def linear_density(f, slope):
    """Replace Φσ by slope·t, so every section has ΔΦσ = slope·δ exactly."""
    net = IntegralNetwork(Sequential(Select([0]), Linear(1, 1)), IN_FEATURES)
    with torch.no_grad():
        net.body.blocks[1].weight.fill_(slope)
        net.body.blocks[1].bias.zero_()
    f.nets[0] = net
    return f


def test_opaque_sections_are_finite():
    f = linear_density(field(n_sections=16, sampler=UniformConfig()), 4e4)  # τ = 1e4 per section
    rays = make_rays(16)
    out = f.render_integral(rays, 1.0)
    assert torch.isfinite(out["rgb"]).all()
    torch.testing.assert_close(out["acc"], torch.ones(16))
    g = f.render_grad(rays, 1.0)
    g["rgb"].sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in f.parameters() if p.grad is not None)


def test_near_at_or_beyond_far_renders_background():
    f = field(n_sections=8)
    rays = make_rays(8, near=3.0, far=3.0)
    rays.far[4:] = 1.0  # near > far
    out = f.render_integral(rays, torch.tensor([0.2, 0.4, 0.6]))
    torch.testing.assert_close(out["rgb"], torch.tensor([[0.2, 0.4, 0.6]]).expand(8, 3))
    assert (out["acc"] == 0).all()
    g = f.render_grad(rays, 1.0)
    g["rgb"].sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in f.parameters() if p.grad is not None)


def test_near_zero_width_sections_and_n64():
    f = field(n_sections=64, sampler=UniformConfig())
    rays = make_rays(8, near=2.0, far=6.0)
    out = f.render_integral(rays, 1.0)
    assert torch.isfinite(out["rgb"]).all() and out["posts"].shape == (8, 65)
    tiny = make_rays(8, near=2.0, far=2.0 + 1e-6)  # sections of width 1.6e-8
    out = f.render_integral(tiny, 1.0)
    assert torch.isfinite(out["rgb"]).all()
    torch.testing.assert_close(out["rgb"], torch.ones(8, 3), rtol=0, atol=1e-4)


def test_negative_density_increments_are_clamped_and_counted():
    f = linear_density(field(n_sections=8, sampler=UniformConfig()), -1.0)
    out = f.render_integral(make_rays(8), 1.0)
    assert out["negative_sections"].item() == 8 * 8
    assert (out["acc"] == 0).all() and torch.isfinite(out["rgb"]).all()


def test_float32_cancellation_against_float64():
    """Narrow sections on long rays: float32 ΔΦ loses digits; float64 evaluation is the
    reference, and float32 stays within a small colour error."""
    f = field(n_sections=64, sampler=UniformConfig(), density_activation="softplus")
    rays = make_rays(32, near=0.5, far=40.0)
    with torch.no_grad():
        ref = f.render_integral(rays, 1.0, FieldRenderOptions(dtype=torch.float64))
        low = f.render_integral(rays, 1.0)
    assert (ref["rgb"] - low["rgb"]).abs().max() < 1e-3
