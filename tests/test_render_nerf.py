"""The NeRF baseline: NeRF's layer layout, one render against a hand-written NeRF
(``render_rays``/``raw2outputs``) with the same weights, coarse samples, σ noise, pre-NDC view
directions, inverse-CDF sampling, evaluation counts, training through the real Trainer (coarse +
fine loss), rendering through render_split, config errors."""

import pytest
import torch

from autoint_cli.config import load_config
from autoint_cli.errors import UserError
from autoint_cli.evaluation.views import RenderRequest, render_split
from autoint_cli.rays import Rays
from autoint_cli.rays.container import NdcCamera
from autoint_cli.render.model import RenderOptions
from autoint_cli.render.nerf import Nerf, NerfConfig
from autoint_cli.render.samplers.coarse_fine import CoarseFineConfig, sample_pdf
from autoint_cli.render.samplers.grid import GridConfig
from autoint_cli.render.samplers.hierarchical import HierarchicalConfig
from autoint_cli.render.samplers.network import PaperConfig, QuantileConfig
from autoint_cli.render.samplers.uniform import UniformConfig
from autoint_cli.render.samplers.uniform import jittered_linspace as coarse_samples
from autoint_cli.training.config import RunConfig
from autoint_cli.training.run import scene_source
from autoint_cli.training.trainer import Trainer, build_model

SMALL = dict(width=16, layers=4, skip=1, position_bands=3, direction_bands=1)
TINY = [
    "model=nerf",
    "nerf.width=32",
    "nerf.layers=3",
    "nerf.skip=1",
    "nerf.position_bands=4",
    "nerf.direction_bands=-1",
    "nerf.samples=16",
    "nerf.sampler.fine=16",
    "train.rays_per_step=128",
    "train.chunk=64",
    "train.lr=5e-3",
    "train.val_every=0",
    "render.chunk=512",
]


def make_rays(n: int) -> Rays:
    g = torch.Generator().manual_seed(1)
    d = torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=-1)
    return Rays(-3 * d, d, torch.full((n,), 2.0), torch.full((n,), 4.0), torch.zeros(n, 6))


def test_sample_pdf_inverts_the_cdf_of_a_hand_case():
    # bins [0, 1, 3], weights [1, 3]: cdf [0, 1/4, 1]; u = 0, 1/4, 1/2, 3/4, 1
    t = sample_pdf(torch.tensor([[0.0, 1, 3]]), torch.tensor([[1.0, 3]]), 5, True, eps=0)
    assert t[0].tolist() == pytest.approx([0.0, 1.0, 1 + 2 / 3, 1 + 4 / 3, 3.0])


def test_sample_pdf_random_samples_follow_the_weights():
    g = torch.Generator().manual_seed(0)
    bins = torch.tensor([[0.0, 1.0, 2.0, 3.0]])
    t = sample_pdf(bins, torch.tensor([[0.0, 1.0, 3.0]]), 40000, False, g)
    frac = [((t >= a) & (t < a + 1)).float().mean().item() for a in (0, 1, 2)]
    assert frac == pytest.approx([0.0, 0.25, 0.75], abs=0.01)  # eps 1e-5: bin 0 ≈ empty
    flat = sample_pdf(bins, torch.zeros(1, 3), 30000, False, g)  # all-zero weights: uniform
    assert flat.mean().item() == pytest.approx(1.5, abs=0.02)


def test_layer_layout_is_nerfs():
    model = Nerf(NerfConfig())  # skips=[4]: PE(x) joins the output of layer 4
    widths = [layer.in_features for layer in model.coarse.trunk]
    assert widths == [63, 256, 256, 256, 256, 319, 256, 256]
    assert model.coarse.view.in_features == 256 + 27 and model.coarse.view.out_features == 128
    small = Nerf(NerfConfig(**SMALL)).coarse
    assert [layer.in_features for layer in small.trunk] == [21, 16, 16 + 21, 16]
    no_view = Nerf(NerfConfig(**{**SMALL, "direction_bands": -1}))
    assert not hasattr(no_view.coarse, "view")


def nerf_embed(x, bands):
    """NeRF's ``get_embedder``: x, then sin and cos interleaved per band."""
    out = [x]
    for k in range(bands):
        out += [torch.sin(2.0**k * x), torch.cos(2.0**k * x)]
    return torch.cat(out, -1)


def nerf_columns(bands):
    """Our encoding's column of each of NeRF's features (ours: x, all sines, all cosines)."""
    cols = [0, 1, 2]
    for k in range(bands):
        cols += [3 + 3 * k + j for j in range(3)] + [3 + 3 * (bands + k) + j for j in range(3)]
    return torch.tensor(cols)


def nerf_network(net, cfg, pts, views):
    """NeRF's ``NeRF.forward`` (use_viewdirs) with the weights of ``net``: raw [n, 4] (rgb, σ)."""
    pc, vc = nerf_columns(cfg.position_bands), nerf_columns(cfg.direction_bands)
    pos = len(pc)
    input_pts, input_views = (
        nerf_embed(pts, cfg.position_bands),
        nerf_embed(views, cfg.direction_bands),
    )
    h = input_pts
    for i, layer in enumerate(net.trunk):
        w = layer.weight.clone()
        if i == 0:
            w = w[:, pc]
        elif i == cfg.skip + 1:
            w[:, :pos] = layer.weight[:, pc]
        h = torch.relu(h @ w.T + layer.bias)
        if i in [cfg.skip]:
            h = torch.cat([input_pts, h], -1)
    alpha = h @ net.sigma.weight.T + net.sigma.bias
    feature = h @ net.feature.weight.T + net.feature.bias
    wv = net.view.weight.clone()
    wv[:, -len(vc) :] = net.view.weight[:, -len(vc) :][:, vc]
    h = torch.relu(torch.cat([feature, input_views], -1) @ wv.T + net.view.bias)
    rgb = h @ net.rgb.weight.T + net.rgb.bias
    return torch.cat([rgb, alpha], -1)


def nerf_sample_pdf(bins, weights, n):
    """NeRF's ``sample_pdf`` with det=True."""
    weights = weights + 1e-5
    pdf = weights / torch.sum(weights, -1, keepdim=True)
    cdf = torch.cat([torch.zeros_like(pdf[..., :1]), torch.cumsum(pdf, -1)], -1)
    u = torch.linspace(0.0, 1.0, n, dtype=bins.dtype).expand(*cdf.shape[:-1], n).contiguous()
    inds = torch.searchsorted(cdf, u, right=True)
    below = torch.max(torch.zeros_like(inds - 1), inds - 1)
    above = torch.min((cdf.shape[-1] - 1) * torch.ones_like(inds), inds)
    cdf_g = torch.stack([cdf.gather(-1, below), cdf.gather(-1, above)], -1)
    bins_g = torch.stack([bins.gather(-1, below), bins.gather(-1, above)], -1)
    denom = cdf_g[..., 1] - cdf_g[..., 0]
    denom = torch.where(denom < 1e-5, torch.ones_like(denom), denom)
    return bins_g[..., 0] + (u - cdf_g[..., 0]) / denom * (bins_g[..., 1] - bins_g[..., 0])


def nerf_raw2outputs(raw, z_vals, rays_d):
    """NeRF's ``raw2outputs`` (white background, no noise) → rgb_map, weights."""
    dists = z_vals[..., 1:] - z_vals[..., :-1]
    dists = torch.cat([dists, torch.full_like(dists[..., :1], 1e10)], -1)
    dists = dists * torch.norm(rays_d[..., None, :], dim=-1)
    alpha = 1.0 - torch.exp(-torch.relu(raw[..., 3]) * dists)
    ones = torch.ones_like(alpha[:, :1])
    weights = alpha * torch.cumprod(torch.cat([ones, 1.0 - alpha + 1e-10], -1), -1)[:, :-1]
    rgb_map = torch.sum(weights[..., None] * torch.sigmoid(raw[..., :3]), -2)
    return rgb_map + (1.0 - weights.sum(-1)[..., None]), weights


def test_one_render_matches_a_hand_written_nerf():
    torch.manual_seed(3)
    cfg = NerfConfig(width=32, layers=5, skip=2, position_bands=4, direction_bands=2,
                     samples=16, sampler=CoarseFineConfig(fine=24))  # fmt: skip
    model = Nerf(cfg).double()
    for p in model.parameters():  # larger weights than the default init: a non-trivial σ
        p.data.mul_(2.0)
    g = torch.Generator().manual_seed(5)
    n = 7
    o, d = torch.randn(n, 3, generator=g).double(), torch.randn(n, 3, generator=g).double()
    viewdirs = torch.nn.functional.normalize(torch.randn(n, 3, generator=g).double(), dim=-1)
    near, far = torch.full((n,), 0.5).double(), torch.full((n,), 2.0).double()
    rays = Rays(o, d, near, far, torch.zeros(n, 6).double(), viewdirs)  # d not unit, as NDC
    out = model.render(rays, torch.ones(3).double())

    def run(net, z):
        pts = o[:, None] + d[:, None] * z[..., None]
        raw = nerf_network(
            net, cfg, pts.reshape(-1, 3), viewdirs[:, None].expand_as(pts).reshape(-1, 3)
        )
        return nerf_raw2outputs(raw.view(n, -1, 4), z, d)

    z = (
        near[:, None] * (1 - torch.linspace(0, 1, 16).double())
        + far[:, None] * torch.linspace(0, 1, 16).double()
    )
    _, weights = run(model.coarse, z)
    z_samples = nerf_sample_pdf(0.5 * (z[..., 1:] + z[..., :-1]), weights[..., 1:-1], 24)
    rgb, _ = run(model.fine, torch.sort(torch.cat([z, z_samples], -1), -1).values)
    assert (rgb - 1).abs().mean() > 0.05 and (rgb - rgb.mean(0)).abs().max() > 0.01  # not trivial
    torch.testing.assert_close(out.rgb, rgb, rtol=0, atol=1e-8)


def test_coarse_samples_are_nerfs_linspace_and_perturbation():
    near, far = torch.tensor([2.0, 0.0]), torch.tensor([6.0, 1.0])
    t = coarse_samples(near, far, 5, None, False)
    torch.testing.assert_close(t, torch.stack([torch.linspace(2, 6, 5), torch.linspace(0, 1, 5)]))
    g = torch.Generator().manual_seed(0)
    tj = torch.stack([coarse_samples(near, far, 5, g, True) for _ in range(2000)])  # [k, 2, 5]
    lower = torch.tensor([[2.0, 2.5, 3.5, 4.5, 5.5], [0, 0.125, 0.375, 0.625, 0.875]])
    upper = torch.tensor([[2.5, 3.5, 4.5, 5.5, 6.0], [0.125, 0.375, 0.625, 0.875, 1.0]])
    assert (tj >= lower).all() and (tj <= upper).all()
    torch.testing.assert_close(tj.mean(0), (lower + upper) / 2, atol=0.03, rtol=0)


def test_sigma_noise_only_in_training():
    rays = make_rays(6)
    noisy = Nerf(NerfConfig(**SMALL, raw_noise_std=1.0))
    clean = Nerf(NerfConfig(**SMALL))
    clean.load_state_dict(noisy.state_dict())

    def train(m):
        return m.render_train(rays, torch.ones(3), torch.Generator().manual_seed(0)).rgb

    assert (train(noisy) - train(clean)).abs().max() > 1e-3
    torch.testing.assert_close(train(noisy), train(noisy))  # reproducible from the generator
    torch.testing.assert_close(noisy.render(rays).rgb, clean.render(rays).rgb)


def world_rays(o, d, up, near, far, ndc: bool):
    """`Rays.from_world` for a 40×60 camera of focal 50 (NDC near plane 1)."""
    return Rays.from_world(o, d, up, near, far, NdcCamera(40, 60, 50.0, 1.0) if ndc else None)


def test_ndc_rays_carry_the_unit_world_direction():
    o = torch.tensor([[0.1, -0.2, 0.0], [0.3, 0.1, 0.2]])
    d = torch.tensor([[0.2, 0.1, -1.0], [-0.3, 0.2, -1.0]])
    rays = world_rays(o, d, torch.tensor([0.0, 1, 0]), 0.0, 1.0, True)
    torch.testing.assert_close(rays.viewdirs, torch.nn.functional.normalize(d, dim=-1))
    assert (
        rays.view_directions() - torch.nn.functional.normalize(rays.directions, dim=-1)
    ).abs().max() > 0.1
    world = world_rays(o, d, torch.tensor([0.0, 1, 0]), 2.0, 6.0, False)
    torch.testing.assert_close(world.view_directions(), world.directions)
    assert (
        rays[1:].viewdirs.shape == (1, 3) and Rays(o, d, o[:, 0], o[:, 0], o)[1:].viewdirs is None
    )


def test_render_outputs_and_evaluation_counts():
    model = Nerf(NerfConfig(**SMALL))
    out = model.render(make_rays(10), torch.ones(3))
    assert out.rgb.shape == (10, 3) and out.depth.shape == (10,)
    assert out.acc.shape == (10,) and out.totals == {} and out.settings == {}
    assert out.evals_per_ray == 256  # coarse net on 64, fine net on 64 + 128
    assert out.evals_per_ray_actual.item() == 256
    assert ((out.depth >= 2) | (out.acc < 1e-6)).all() and (out.depth <= 4).all()
    coarse_only = Nerf(NerfConfig(**SMALL, sampler=CoarseFineConfig(fine=0)))
    assert coarse_only.render(make_rays(3)).evals_per_ray == 64


def test_empty_rays_cost_nothing_and_render_the_background():
    model = Nerf(NerfConfig(**SMALL))
    rays = make_rays(8)
    rays.far[:4] = rays.near[:4]  # e.g. outside the scene's box
    out = model.render(rays, torch.tensor([0.2, 0.4, 0.6]))
    assert out.rgb[:4].tolist() == [pytest.approx([0.2, 0.4, 0.6])] * 4
    assert out.evals_per_ray_actual.item() == 128


def test_training_includes_the_coarse_loss():
    model = Nerf(NerfConfig(**SMALL))
    out = model.render_train(make_rays(6), torch.ones(3), torch.Generator().manual_seed(0))
    assert out.rgb.shape == out.colors["rgb_coarse"].shape == (6, 3)
    out.colors["rgb_coarse"].sum().backward()
    assert model.coarse.trunk[0].weight.grad.abs().sum() > 0
    assert model.fine.trunk[0].weight.grad is None  # the fine samples are detached


@pytest.fixture
def scene_dir(written):
    return written["root"] / "blender"


def test_nerf_trains_and_renders_through_the_pipeline(scene_dir, tmp_path):
    cfg = load_config(RunConfig, None, [f"data.path={scene_dir}", *TINY, "train.steps=40"])
    assert isinstance(build_model(cfg), Nerf)
    source = scene_source(cfg)
    trainer = Trainer(cfg, tmp_path, source, torch.device("cpu"))
    first = trainer.train_step()
    assert first.loss > 10 ** (-first.psnr / 10)  # fine + coarse MSE > fine MSE alone
    logs = []
    trainer.fit(on_log=logs.append)
    assert trainer.step == 40
    assert logs[-1].loss < first.loss * 0.7
    res = render_split(
        trainer.model.eval(),
        source,
        RenderRequest.for_run(cfg, "test"),
        tmp_path / "r",
        trainer.device,
    )
    s = res.stats
    assert s["model"] == "nerf" and s["n_sections"] is None
    assert s["evals_per_ray"] == 16 + 32 and s["evals_per_ray_actual"] == pytest.approx(48)


def test_bad_nerf_config_names_the_key():
    with pytest.raises(UserError, match="nerf.skip"):
        load_config(RunConfig, None, ["model=nerf", "nerf.skip=7"])  # no layer after it
    with pytest.raises(UserError, match="nerf.raw_noise_std"):
        load_config(RunConfig, None, ["model=nerf", "nerf.raw_noise_std=-1"])
    with pytest.raises(UserError, match="key 'model'"):
        load_config(RunConfig, None, ["model=mipnerf"])


SAMPLERS = {  # kind → (settings, networks NeRF builds, extra evaluations per ray at N + 1 = 8)
    "uniform": (UniformConfig(jitter=True), 1, 0),
    "paper": (PaperConfig(width=16, layers=2), 1, 1),
    "quantile": (QuantileConfig(width=16, layers=2, bins=8), 1, 1),
    "hierarchical": (HierarchicalConfig(coarse=6), 2, 7),
    "grid": (GridConfig(resolution=4, warmup=0), 1, 0),
    "coarse-fine": (CoarseFineConfig(fine=4), 2, 8),
}


@pytest.mark.parametrize("kind", sorted(SAMPLERS))
def test_nerf_trains_and_renders_with_every_sampler(kind):
    """Any sampler's points: a probing sampler gets the coarse network as its probe (and its
    render enters the loss), any other sampler's points are rendered by the one network."""
    settings, nets, extra = SAMPLERS[kind]
    torch.manual_seed(0)
    model = Nerf(NerfConfig(**SMALL, samples=8, sampler=settings))
    assert (model.fine is not None) == (nets == 2)
    rays, g = make_rays(16), torch.Generator().manual_seed(0)
    model.prepare_training(lambda n: rays)
    out = model.render_train(rays, torch.ones(3), g)
    assert ("rgb_coarse" in out.colors) == (nets == 2)
    sum(c.sum() for c in out.colors.values()).backward()
    assert all(p.grad is not None for p in model.coarse.parameters() if p.dim() > 1)
    model.after_step()
    with torch.no_grad():
        got = model.render(rays, torch.ones(3), RenderOptions(keep_samples=True))
    points = 8 + (4 if kind == "coarse-fine" else 0)
    assert got.evals_per_ray == points + extra and got.samples.shape == (16, points)
    assert (got.samples.diff(dim=-1) >= 0).all() and got.weights.shape == (16, points)
    assert torch.isfinite(got.rgb).all() and got.rgb.shape == (16, 3)
