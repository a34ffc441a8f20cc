"""The training/rendering consistency report and its remedies on hand-built fields."""

import math

import pytest
import torch

from autoint_cli.engine import IntegralNetwork, Linear, Product, Select, Sequential
from autoint_cli.evaluation.consistency import consistency
from autoint_cli.render.compositing import composite, weights_from_optical_depth
from autoint_cli.render.field import IN_FEATURES, FieldConfig, RadianceField, Rays
from autoint_cli.render.samplers.uniform import UniformConfig

SMALL = dict(width=16, layers=2, position_bands=2, orientation_bands=0, sampler=UniformConfig())


def rays_with_sign(n=40, seed=0):
    """Rays whose origin x is negative for the first quarter, positive for the rest."""
    g = torch.Generator().manual_seed(seed)
    o = torch.rand(n, 3, generator=g) + 0.1
    o[: n // 4, 0] *= -1
    d = torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=-1)
    return Rays(o, d, torch.full((n,), 1.0), torch.full((n,), 3.0), torch.zeros(n, 6))


def hand_built(sigma_body, n_sections=8, k=1):
    """A field with Φσ = ``sigma_body`` and Φc = t·(0.1, 0.2, 0.3) (constant colour)."""
    torch.manual_seed(0)
    f = RadianceField(FieldConfig(n_sections=n_sections, samples_per_section=k, **SMALL))
    color = IntegralNetwork(Sequential(Select([0]), Linear(1, 3)), IN_FEATURES)
    with torch.no_grad():
        color.body.blocks[1].weight.copy_(torch.tensor([[0.1], [0.2], [0.3]]))
        color.body.blocks[1].bias.zero_()
    f.nets[0], f.nets[1] = IntegralNetwork(sigma_body, IN_FEATURES), color
    return f


def test_negative_fraction_of_a_field_with_known_sign():
    """Φσ = t·o_x: every section of a ray with o_x < 0 has ΔΦσ < 0, no other. Φ is linear in t,
    so grad and integral renders are the same image (infinite PSNR up to rounding)."""
    f = hand_built(Product(Select([0]), Select([1])))
    rays = rays_with_sign(40)
    report = consistency(f, rays, 1.0, chunk=7)
    assert report["negative_sections"] == 10 * 8 and report["sections"] == 40 * 8
    assert report["negative_fraction"] == pytest.approx(0.25)
    assert report["grad_integral_psnr"] > 100
    # a list of views pools alike; rays with near = far count no sections
    empty = rays_with_sign(4)
    empty.far = empty.near.clone()
    pooled = consistency(f, [rays[:20], rays[20:], empty], 1.0, chunk=64)
    assert pooled["sections"] == 320 and pooled["negative_fraction"] == pytest.approx(0.25)


def test_gap_of_a_cubic_density_matches_the_closed_form():
    """Φσ = t³: with K = 1 midpoint sample the grad render uses τ = 3m²δ per section, the
    integral render τ = ΔΦσ = 3m²δ + δ³/4; both composite the same constant colour."""
    t = Select([0])
    f = hand_built(Product(t, t, t), n_sections=4)
    n = 6
    rays = Rays(
        torch.zeros(n, 3),
        torch.ones(n, 3),
        torch.full((n,), 0.2),
        torch.linspace(0.4, 0.9, n),
        torch.zeros(n, 6),
    )
    posts = f.posts(rays)
    lo, hi = posts[:, :-1], posts[:, 1:]
    mid, delta = (lo + hi) / 2, hi - lo
    color = torch.sigmoid(torch.tensor([0.1, 0.2, 0.3])).expand(n, 4, 3)
    renders = []
    for tau in (3 * mid**2 * delta, hi**3 - lo**3):
        w, t_end = weights_from_optical_depth(tau)
        renders.append(composite(w, color, t_end, 1.0, mid)["rgb"])
    mse = (renders[0] - renders[1]).pow(2).mean().item()
    report = consistency(f, rays, 1.0, chunk=64)
    assert report["negative_fraction"] == 0.0
    assert report["grad_integral_psnr"] == pytest.approx(-10 * math.log10(mse), abs=1e-3)


def test_negative_penalty_is_the_weighted_mean_negative_depth():
    f = hand_built(Product(Select([0]), Select([1])), n_sections=4, k=2)
    f.cfg.negative_penalty = 0.5
    rays = rays_with_sign(8)  # rays 0, 1 have o_x < 0: ∂Φσ/∂t = o_x everywhere
    out = f.render_grad(rays, 1.0, jitter=False)
    delta = (rays.far - rays.near) / 4  # uniform posts
    expected = 0.5 * (-rays.origins[:2, 0] * delta[:2]).sum() * 4 * 2 / (8 * 4 * 2)
    torch.testing.assert_close(out["loss_negative_penalty"], expected)
    out["loss_negative_penalty"].backward()
    assert not f.nets[1].body.blocks[1].weight.grad.any()  # only σ is penalised


def test_integral_loss_output_is_the_integral_render():
    torch.manual_seed(0)
    f = RadianceField(FieldConfig(n_sections=6, integral_loss=True, **SMALL))
    rays = rays_with_sign(10)
    out = f.render_train(rays, 1.0, torch.Generator().manual_seed(0))
    torch.testing.assert_close(out.colors["rgb_integral"], f.render_integral(rays, 1.0)["rgb"])
    out.colors["rgb_integral"].sum().backward()
    assert all(p.grad is not None for p in f.sampler.parameters())  # it trains the sampler too


def test_trainer_adds_the_loss_terms(written, tmp_path):
    """Same weights, rays and samples: the first loss grows by w·penalty, linear in w, and the
    integral loss adds a second MSE; the PSNR (of rgb alone) is unchanged."""
    from autoint_cli.config import load_config
    from autoint_cli.training.config import RunConfig
    from autoint_cli.training.run import scene_source
    from autoint_cli.training.trainer import Trainer

    tiny = [
        f"data.path={written['root'] / 'blender'}",
        "field.n_sections=4",
        "field.width=16",
        "field.layers=2",
        "field.position_bands=2",
        "field.orientation_bands=0",
        "field.sampler.width=16",
        "field.sampler.layers=2",
        "train.rays_per_step=32",
    ]
    logs = {}
    for name, extra in {
        "0": [],
        "1": ["field.negative_penalty=1"],
        "2": ["field.negative_penalty=2"],
        "i": ["field.integral_loss=true"],
    }.items():
        cfg = load_config(RunConfig, None, [*tiny, *extra])
        logs[name] = Trainer(
            cfg, tmp_path / name, scene_source(cfg), torch.device("cpu")
        ).train_step()
    assert logs["1"].psnr == logs["0"].psnr == logs["2"].psnr == logs["i"].psnr
    assert logs["1"].loss > logs["0"].loss and logs["i"].loss > logs["0"].loss
    assert logs["2"].loss - logs["0"].loss == pytest.approx(2 * (logs["1"].loss - logs["0"].loss))
