"""The hierarchical sampler: posts at the quantiles of the field's own coarse Φσ pass.

Bin weights against a hand computation on a box density, stop-gradient, posts monotone and
spanning [near, far] exactly with the minimum width for N = 1 … 256, the collapse guard, the
evaluation count, and `autoint train` / `autoint eval` end to end."""

import dataclasses
import math

import pytest
import torch

from autoint_cli.cli.main import main
from autoint_cli.evaluation import read_metrics_json
from autoint_cli.rays import Rays
from autoint_cli.render.field import FieldConfig, FieldRenderOptions, RadianceField
from autoint_cli.render.model import linear_flops
from autoint_cli.render.samplers.hierarchical import (
    HierarchicalConfig,
    coarse_pdf,
    guard_share,
    hierarchical_posts,
    optical_depth,
)

from .test_training import TINY


def box_phi(a, b, s):
    """Φσ(t) = ∫_0^t σ of the box density σ = s on [a, b] (per ray: a, b, s [n_rays])."""
    a, b, s = (torch.as_tensor(v, dtype=torch.float32).reshape(-1, 1) for v in (a, b, s))
    return lambda t: s * (t.clamp(a, b) - a)


def depth(phi):
    """The optical depth of the intervals between distances t from Φσ = ``phi`` (relu)."""
    return lambda t: optical_depth(phi(t), t)


def test_bin_weights_and_posts_of_a_box_density():
    """σ = 2 on [1.5, 2.5] of [0, 4], N_c = 4: τ = (0, 1, 1, 0)."""
    near, far = torch.zeros(1), torch.full((1,), 4.0)
    coarse = torch.linspace(0.0, 4.0, 5).unsqueeze(0)
    tau = optical_depth(box_phi(1.5, 2.5, 2.0)(coarse), coarse)
    torch.testing.assert_close(tau, torch.tensor([[0.0, 1.0, 1.0, 0.0]]))
    e = math.exp(-1.0)
    w = torch.tensor([[0.0, 1 - e, e * (1 - e), 0.0]])  # T_j (1 − e^(−τ_j))
    pdf = 0.9 * w / w.sum() + 0.1 / 4
    torch.testing.assert_close(coarse_pdf(tau, 0.1), pdf)
    # N = 2: the median lies in bin 1 (CDF 0.025 at its left edge, 0.025 + p_1 > ½ at its right)
    posts = hierarchical_posts(depth(box_phi(1.5, 2.5, 2.0)), near, far, 2, 4, 0.1, 0.0)
    median = 1.0 + (0.5 - 0.025) / pdf[0, 1].item()
    torch.testing.assert_close(posts, torch.tensor([[0.0, median, 4.0]]))


def test_softplus_depth_and_an_empty_ray():
    coarse = torch.linspace(0.0, 2.0, 3).unsqueeze(0)  # δ = 1
    phi = torch.tensor([[0.0, 1.0, 1.0]])
    tau = optical_depth(phi, coarse, "softplus")
    sp = torch.nn.functional.softplus
    torch.testing.assert_close(
        tau, torch.stack([sp(torch.tensor(1.0)), sp(torch.tensor(0.0))])[None]
    )
    # no density at all: the uniform pdf (not 0/0)
    torch.testing.assert_close(coarse_pdf(torch.zeros(1, 5), 0.1), torch.full((1, 5), 0.2))


def random_boxes(n, seed):
    g = torch.Generator().manual_seed(seed)
    near = torch.rand(n, generator=g) * 2
    far = near + 0.5 + torch.rand(n, generator=g) * 4
    a = near + (far - near) * torch.rand(n, generator=g) * 0.8
    b = a + (far - a) * torch.rand(n, generator=g)
    s = 10 ** (torch.rand(n, generator=g) * 4 - 1)  # 0.1 … 1000
    return near, far, box_phi(a, b, s)


@pytest.mark.parametrize("jitter", [False, True])
def test_posts_monotone_span_min_width_for_every_n(jitter):
    near, far, phi = random_boxes(20, 0)
    g = torch.Generator().manual_seed(1)
    for n in range(1, 257):
        posts = hierarchical_posts(
            depth(phi), near, far, n, 16, 0.1, 0.05, generator=g, jitter=jitter
        )
        assert posts.shape == (20, n + 1)
        assert torch.equal(posts[:, 0], near) and torch.equal(posts[:, -1], far)
        widths = posts.diff(dim=-1)
        assert (widths >= 0.05 * (far - near)[:, None] / n * (1 - 1e-4)).all(), n


def test_jitter_moves_the_posts_and_render_posts_are_deterministic():
    near, far, phi = random_boxes(8, 2)
    a = hierarchical_posts(depth(phi), near, far, 8, 16, 0.1, 0.05)
    assert torch.equal(a, hierarchical_posts(depth(phi), near, far, 8, 16, 0.1, 0.05))
    g = torch.Generator().manual_seed(0)
    b = hierarchical_posts(depth(phi), near, far, 8, 16, 0.1, 0.05, generator=g, jitter=True)
    assert not torch.allclose(a, b)


@pytest.mark.parametrize("n", [1, 4, 8, 32, 128])
@pytest.mark.parametrize("floor", [0.05, 0.1, 0.5])
def test_collapse_guard(n, floor):
    """No section spans more of the ray than the floor allows, on a spread density (wide
    boxes) and on a delta-like one (width 1e-4, optical depth 10); the delta's section is
    resolved by most of the posts."""
    near, far = torch.full((16,), 2.0), torch.full((16,), 6.0)
    g = torch.Generator().manual_seed(n)
    centre = 2.5 + 3 * torch.rand(16, generator=g)
    spread = box_phi(near, far - 0.5 * torch.rand(16, generator=g), 0.3)
    delta = box_phi(centre, centre + 1e-4, 1e5)
    for phi in (spread, delta):
        for jitter in (False, True):
            posts = hierarchical_posts(
                depth(phi), near, far, n, 16, floor, 0.05, generator=g, jitter=jitter
            )
            share = (posts.diff(dim=-1) / (far - near)[:, None]).max()
            assert share <= guard_share(n, floor, 0.05, jitter) + 1e-6
    # the delta's coarse bin holds mass ≥ 1 − floor: about that share of the N + 1 posts lie
    # within that bin's width (0.25) plus the minimum width's shift (0.05 · 4) of the delta
    posts = hierarchical_posts(depth(delta), near, far, n, 16, floor, 0.05)
    near_delta = ((posts - centre[:, None]).abs() < 0.25 + 0.2).sum(-1)
    assert (near_delta >= int((1 - floor) * n) - 1).all()


SMALL = dict(width=16, layers=3, position_bands=3, orientation_bands=1)


def make_field(coarse=16, **kw):
    torch.manual_seed(0)
    sampler = HierarchicalConfig(coarse=coarse)
    return RadianceField(FieldConfig(n_sections=8, sampler=sampler, **SMALL, **kw))


def make_rays(n=12):
    g = torch.Generator().manual_seed(0)
    o = torch.randn(n, 3, generator=g) * 0.2 + torch.tensor([0.0, 0.0, 4.0])
    d = torch.nn.functional.normalize(
        torch.randn(n, 3, generator=g) * 0.2 - torch.tensor([0, 0, 1.0]), dim=-1
    )
    return Rays(o, d, torch.full((n,), 2.0), torch.full((n,), 6.0), torch.randn(n, 6, generator=g))


@pytest.mark.parametrize("shared_trunk", [False, True])
def test_stop_gradient_and_training_gradients(shared_trunk):
    f, rays = make_field(shared_trunk=shared_trunk), make_rays()
    assert not list(f.sampler.parameters())  # no sampling network, no parameters of its own
    posts = f.samples(rays, generator=torch.Generator().manual_seed(0), train=True).t
    assert not posts.requires_grad and posts.grad_fn is None
    assert all(p.grad is None for p in f.parameters())
    # the training render still trains every integral network (through the grad samples)
    out = f.render_train(rays, 1.0, torch.Generator().manual_seed(0))
    out.rgb.sum().backward()
    # (every weight matrix; a final bias is a constant of Φ and gets none through ∂Φ/∂t)
    assert all(p.grad is not None for p in f.parameters())
    assert all(p.grad.abs().sum() > 0 for p in f.parameters() if p.dim() > 1)
    assert not out.extras["posts"].requires_grad


def test_render_counts_the_coarse_pass():
    f, rays = make_field(coarse=12), make_rays()
    for n in (4, 8, 20):  # any N
        out = f.render_integral(rays, 1.0, FieldRenderOptions(n_sections=n))
        assert out["posts"].shape == (12, n + 1)
        assert out["evals_per_ray"].item() == (n + 1) * 2 + 13
        assert out["evals_per_ray_actual"].item() == pytest.approx((n + 1) * 2 + 13)
    on, off = f.flops_per_ray(), f.flops_per_ray(FieldRenderOptions(use_sampler=False))
    assert on - off == 13 * linear_flops(f.nets[0])
    off_out = f.render_integral(rays, 1.0, FieldRenderOptions(use_sampler=False))
    assert off_out["evals_per_ray"].item() == 9 * 2
    assert not torch.allclose(f.render_integral(rays, 1.0)["posts"], off_out["posts"])


def test_any_run_renders_with_hierarchical_posts_untrained():
    """`untrained_sampler`: a field trained with uniform posts renders with hierarchical ones
    (``FieldRenderOptions.sampler``) exactly as a field built with that sampler and the same
    weights; the coarse pass is counted; samplers that learn are refused."""
    from autoint_cli.render.samplers import untrained_kinds, untrained_sampler
    from autoint_cli.render.samplers.uniform import UniformConfig

    plain = make_field()
    trained_uniform = RadianceField(dataclasses.replace(plain.cfg, sampler=UniformConfig()))
    trained_uniform.load_state_dict(plain.state_dict(), strict=False)
    assert untrained_kinds() == ("hierarchical",)
    swap = FieldRenderOptions(sampler=untrained_sampler("hierarchical", 8))
    rays = make_rays()
    got = trained_uniform.render_integral(rays, 1.0, swap)
    want = plain.render_integral(rays, 1.0, FieldRenderOptions())  # built with hierarchical
    torch.testing.assert_close(got["posts"], want["posts"])
    torch.testing.assert_close(got["rgb"], want["rgb"])
    assert got["evals_per_ray"].item() == want["evals_per_ray"].item() == 9 * 2 + 17
    uniform = trained_uniform.render_integral(rays, 1.0, FieldRenderOptions())
    assert uniform["evals_per_ray"].item() == 9 * 2
    assert not torch.allclose(uniform["posts"], got["posts"])
    assert trained_uniform.flops_per_ray(swap) == plain.flops_per_ray()
    with pytest.raises(KeyError, match="not one of the untrained"):
        untrained_sampler("grid", 8)


def test_bad_settings():
    from autoint_cli.config import ConfigValueError

    for kw in ({"coarse": 0}, {"floor": 0.0}, {"floor": 1.5}):
        with pytest.raises(ConfigValueError):
            HierarchicalConfig(**kw).validate()


def test_train_and_eval_end_to_end(written, tmp_path):
    run, out = tmp_path / "run", tmp_path / "eval"
    sets = [
        f"data.path={written['root'] / 'blender'}",
        *TINY,
        "field.sampler.kind=hierarchical",
        "field.sampler.coarse=6",
        "train.steps=4",
    ]
    assert main(["train", "--run-dir", str(run), *[x for s in sets for x in ("--set", s)]]) == 0
    assert main(["eval", str(run), "--lpips", "none", "--out", str(out)]) == 0
    views, scenes, _ = read_metrics_json(out / "metrics.json")
    assert len(views) == 2 and math.isfinite(scenes[0].psnr) and scenes[0].psnr > 0
