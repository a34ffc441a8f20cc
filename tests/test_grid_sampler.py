"""The grid sampler: a density grid fed by the field's exact bin integrals.

The grid pass's bin densities against a hand computation on a box density, the update rule
(running maximum, decay, cells no ray reached), the stop-gradient (the pass leaves the step's
gradient untouched), span posts monotone and spanning [near, far] with the minimum width for
N = 1 … 256, the collapse guard on spread densities, empty rays skipped only after the warm-up,
and `autoint train` (exact resume with the grid) / `autoint eval` end to end."""

import math

import pytest
import torch

from autoint_cli.cli.main import main
from autoint_cli.evaluation import read_metrics_json
from autoint_cli.rays import Rays
from autoint_cli.render.field import FieldConfig, FieldRenderOptions, RadianceField
from autoint_cli.render.samplers.grid import (
    DensityGrid,
    GridConfig,
    grid_densities,
    segment_bounds,
    span_posts,
    visible_span,
)
from autoint_cli.training.checkpoint import load_latest

from .test_hierarchical_sampler import box_phi, depth, make_rays
from .test_training import TINY


def test_bin_densities_of_a_box_density():
    """σ = 3 on [1.5, 2.5] of [0, 4], P = 4 bins of width 1: means (0, 1.5, 1.5, 0)."""
    near, far = torch.zeros(1), torch.full((1,), 4.0)
    t_mid, density = grid_densities(depth(box_phi(1.5, 2.5, 3.0)), near, far, 4)
    torch.testing.assert_close(t_mid, torch.tensor([[0.5, 1.5, 2.5, 3.5]]))
    torch.testing.assert_close(density, torch.tensor([[0.0, 1.5, 1.5, 0.0]]))
    # a thin surface inside one bin is not missed (a midpoint sample would read 0 there)
    _, thin = grid_densities(depth(box_phi(1.1, 1.2, 50.0)), near, far, 4)
    torch.testing.assert_close(thin, torch.tensor([[0.0, 5.0, 0.0, 0.0]]))


def axis_rays(y, z, near=0.0, far=4.0):
    """Rays along +x from x = −2 at the given (y, z) [n]."""
    n = len(y)
    o = torch.stack([torch.full((n,), -2.0), torch.as_tensor(y), torch.as_tensor(z)], -1)
    d = torch.tensor([[1.0, 0.0, 0.0]]).expand(n, 3)
    return Rays(o.float(), d, torch.full((n,), near), torch.full((n,), far), torch.zeros(n, 6))


def unit_grid(resolution=4, decay=0.5, mode="span"):
    g = DensityGrid(resolution, decay, 8, 0.1, 0.05, mode)
    g.bounds.copy_(torch.tensor([[-2.0] * 3, [2.0] * 3]))
    g.fitted.fill_(True)
    return g


def test_update_is_a_decaying_running_maximum():
    g = unit_grid()
    rays = axis_rays([0.5], [0.5])  # through cells (i, 2, 2), i = 0..3
    g.grid.fill_(4.0)
    t_mid = torch.tensor([[0.5, 1.5, 2.5, 3.5]])  # x = −1.5 … 1.5: one point per cell
    g.record(rays, t_mid, torch.tensor([[1.0, 3.0, 0.0, 9.0]]))
    g.record(rays, t_mid, torch.tensor([[2.0, 0.0, 0.0, 0.0]]))  # a second piece: maximum
    seen = []
    g.apply_update(lambda t: seen.append(t.clone()))
    assert len(seen) == 1 and seen[0].shape == (64,)
    # reached cells: max(γ·4, new); every other cell decays to γ·4 = 2
    torch.testing.assert_close(g.grid[:, 2, 2], torch.tensor([2.0, 3.0, 2.0, 9.0]))
    assert (g.grid[:, 0, 0] == 2.0).all() and int(g.steps) == 1 and g.pending is None
    g.apply_update()  # a step without a pass: only the count
    assert int(g.steps) == 2 and g.grid[3, 2, 2] == 9.0
    # points outside the box are dropped, not clamped onto the border cells
    g.record(rays, torch.tensor([[-1.0, 10.0]]), torch.tensor([[7.0, 7.0]]))
    assert g.pending.max() == -1.0


def test_bounds_hold_every_segment_and_skip_empty_rays():
    rays = make_rays(20)
    rays.far[:3] = rays.near[:3]  # empty rays are left out
    box = segment_bounds(rays.origins, rays.directions, rays.near, rays.far)
    hit = rays.far > rays.near
    for t in (rays.near, rays.far):
        x = rays.origins + t[:, None] * rays.directions
        assert ((x[hit] >= box[0]) & (x[hit] <= box[1])).all()


def test_lookup_is_trilinear_and_zero_outside():
    g = unit_grid(resolution=2)
    g.grid.zero_()
    g.grid[1, 1, 1] = 8.0  # the cell [0, 2]³, centre (1, 1, 1)
    x = torch.tensor([[1.0, 1.0, 1.0], [0.0, 1.0, 1.0], [5.0, 0.0, 0.0]])
    torch.testing.assert_close(g.lookup(x), torch.tensor([8.0, 4.0, 0.0]))


@pytest.mark.parametrize("mode", ["span", "quantile"])
def test_posts_monotone_span_min_width_for_every_n(mode):
    g = unit_grid(resolution=8, mode=mode)
    gen = torch.Generator().manual_seed(0)
    g.grid.copy_(torch.rand(8, 8, 8, generator=gen) ** 8 * 50)  # sparse, peaked densities
    rays = axis_rays(torch.rand(10, generator=gen) * 3 - 1.5, torch.rand(10, generator=gen) - 0.5)
    rays.near += torch.rand(10, generator=gen)
    for n in range(1, 257):
        posts = g.posts(rays, n, torch.Generator().manual_seed(n), jitter=True)
        assert posts.shape == (10, n + 1) and not posts.requires_grad
        assert torch.equal(posts[:, 0], rays.near) and torch.equal(posts[:, -1], rays.far)
        widths = posts.diff(dim=-1)
        assert (widths >= 0.05 * (rays.far - rays.near)[:, None] / n * (1 - 1e-4)).all(), n


def test_span_posts_follow_the_visible_span():
    """A slab of optical depth 10 per bin in bins 10–11 of 32 of [0, 4]: bin 10 takes
    1 − e^(−10) of the weight (bin 11 is hidden behind it), so the span is bin 10 widened by
    one bin each side, [9/32, 12/32] of the ray; N − 2 equal sections lie across it."""
    tau = torch.zeros(1, 32)
    tau[0, 10:12] = 10.0
    posts = span_posts(tau, torch.zeros(1), torch.full((1,), 4.0), 8, 0.0)
    lo, hi = 9 / 32 * 4, 12 / 32 * 4
    torch.testing.assert_close(posts[0, 1:-1], torch.linspace(lo, hi, 7))
    assert posts[0, 0] == 0 and posts[0, -1] == 4
    # an empty ray (grid opacity < 1 %): uniform posts
    empty = span_posts(torch.full((1, 32), 1e-5), torch.zeros(1), torch.full((1,), 4.0), 8, 0.0)
    torch.testing.assert_close(empty, torch.linspace(0, 4, 9)[None])


def test_clip_narrows_the_interval_to_the_visible_span():
    """The slab of the span test: clip posts keep [9/32, 12/32] of [0, 4] and put all N sections
    across it, uniformly; a haze of optical depth 0.005 per bin widens the span unless the
    threshold (0.01) drops it; an empty ray gets an empty interval (the background)."""
    tau = torch.zeros(2, 32)
    tau[:, 10:12] = 10.0
    tau[1] = 1e-5  # nothing to see
    near, far = visible_span(tau, torch.zeros(2), torch.full((2,), 4.0))
    torch.testing.assert_close(near, torch.tensor([9 / 32 * 4, 0.0]))
    torch.testing.assert_close(far, torch.tensor([12 / 32 * 4, 0.0]))
    hazy = tau[:1] + 0.005
    assert visible_span(hazy, torch.zeros(1), torch.full((1,), 4.0))[0] < 9 / 32 * 4 - 0.1
    g = unit_grid(resolution=32, mode="clip")
    g.samples, g.threshold = 32, 0.01
    g.grid[10:12] = 80.0  # the slab x ∈ [−0.75, −0.5]: optical depth 10 per bin of 1/8
    g.grid += 0.04  # haze: 0.005 per bin, under the threshold
    rays = axis_rays([0.5, 0.5, 0.5], [0.5, 0.5, 0.5])
    rays.far[2] = rays.near[2]  # a box miss: left as it is, no lookups
    assert g.carve(rays, warmup=1) is rays  # the warm-up: the whole ray
    g.steps.fill_(1)
    clipped = g.carve(rays, warmup=1)
    # the slab's bins are 10 and 11 of 32 of [0, 4] (x = t − 2), the span bins 9–11, as above
    torch.testing.assert_close(clipped.near, torch.tensor([9 / 8, 9 / 8, 0.0]))
    torch.testing.assert_close(clipped.far, torch.tensor([12 / 8, 12 / 8, 0.0]))
    clipped = clipped[torch.arange(2)]
    for n in (1, 2, 8, 256):
        expected = 9 / 8 + torch.linspace(0, 3 / 8, n + 1).expand(2, n + 1)
        torch.testing.assert_close(g.posts(clipped, n), expected)
    # explore = 1: the first ray keeps its whole interval (uniform posts), the second is clipped
    explored = g.carve(rays, warmup=1, explore=1)
    torch.testing.assert_close(explored.near, torch.tensor([0.0, 9 / 8, 0.0]))
    torch.testing.assert_close(explored.far, torch.tensor([4.0, 12 / 8, 0.0]))
    torch.testing.assert_close(g.posts(explored, 4)[0], torch.linspace(0, 4, 5))


def test_span_end_sets_where_the_visible_span_ends():
    """A slab of optical depth 0.5 per bin in bins 10–15 of 32: bin 10 + k holds
    e^(−k/2)(1 − e^(−1/2)) of the weight, so the cumulative share after it is
    (1 − e^(−(k+1)/2)) / (1 − e^(−3)). It reaches 99.5 % at k = 5 and 90 % at k = 3: the span
    ends one bin after bin 15 by default and after bin 13 with ``end`` = 0.9; a grid with
    ``span_end`` = 0.9 clips the interval there."""
    tau = torch.zeros(1, 32)
    tau[0, 10:16] = 0.5
    near, far = torch.zeros(1), torch.full((1,), 4.0)
    torch.testing.assert_close(visible_span(tau, near, far)[1], torch.tensor([17 / 32 * 4]))
    torch.testing.assert_close(visible_span(tau, near, far, 0.9)[1], torch.tensor([15 / 32 * 4]))
    torch.testing.assert_close(visible_span(tau, near, far, 0.9)[0], torch.tensor([9 / 32 * 4]))
    g = unit_grid(resolution=32, mode="clip")
    g.samples, g.threshold, g.span_end = 32, 0.01, 0.9
    g.grid[10:16] = 4.0  # x ∈ [−0.75, 0]: optical depth 0.5 per bin of 1/8
    g.steps.fill_(1)
    clipped = g.carve(axis_rays([0.5], [0.5]), warmup=1)
    torch.testing.assert_close(clipped.far, torch.tensor([15 / 8]))
    torch.testing.assert_close(clipped.near, torch.tensor([9 / 8]))


@pytest.mark.parametrize("n", [3, 4, 8, 32, 128])
def test_collapse_guard_on_spread_density(n):
    """A spread density (optical depth 0.2 … 8 over the whole ray, evenly): the N − 2 inner
    sections are equal, the sections before and after the span hold at most 0.5 % of the
    weight plus a bin's, and where the medium is not opaque (the span is the whole ray) no
    section takes more than its share 1/(N − 2) of the ray or more weight than that share's."""
    for total in (0.2, 1.0, 8.0):
        tau = torch.full((4, 64), total / 64)
        posts = span_posts(tau, torch.zeros(4), torch.full((4,), 4.0), n, 0.0)
        share = posts.diff(dim=-1) / 4.0
        inner = share[:, 1:-1]
        torch.testing.assert_close(inner, inner[:, :1].expand_as(inner))
        depth = share * total  # each section's optical depth in that medium
        w = torch.exp(-(torch.cumsum(depth, -1) - depth)) * -torch.expm1(-depth)
        bin_weight = -math.expm1(-total / 64)
        assert (w[:, [0, -1]] <= 0.005 + bin_weight + 1e-6).all()
        if total < 5:  # not opaque: 99.5 % of the weight is never reached before far
            assert share.max() <= 1.0 / (n - 2) + 1e-5
            assert w.max() <= -math.expm1(-total / (n - 2)) + 1e-5


SMALL = dict(width=16, layers=3, position_bands=3, orientation_bands=1)


def grid_field(**kw):
    torch.manual_seed(0)
    sampler = GridConfig(**{"resolution": 8, "fraction": 0.5, **kw})
    return RadianceField(FieldConfig(n_sections=8, sampler=sampler, **SMALL))


def test_the_grid_pass_leaves_the_step_gradient_untouched():
    """The pass runs under no_grad and its densities apply after the step: the gradient of a
    step with the pass equals that of the same step without it (grid_every skips it)."""
    rays = make_rays(16)
    grads = []
    for every in (1, 2):
        f = grid_field(every=every)
        f.prepare_training(lambda n: rays)
        f.sampler.density.steps.fill_(1)  # step 1: a pass when every = 1, none when every = 2
        out = f.render_train(rays, 1.0, torch.Generator().manual_seed(0))
        assert (f.sampler.density.pending is not None) == (every == 1)
        out.rgb.sum().backward()
        grads.append([p.grad.clone() for p in f.parameters() if p.grad is not None])
        assert not out.extras["posts"].requires_grad
        assert not any(b.requires_grad for b in f.sampler.density.buffers())
    assert len(grads[0]) == len(grads[1]) > 0
    assert all(torch.equal(a, b) for a, b in zip(*grads, strict=True))


def test_empty_rays_are_skipped_after_the_warm_up():
    f = grid_field(warmup=3)
    rays = make_rays(12)
    f.prepare_training(lambda n: rays)
    before = f.render_integral(rays, 1.0)
    assert before["evals_per_ray_actual"].item() == pytest.approx(9 * 2)  # no grid yet
    f.sampler.density.steps.fill_(3)  # warm-up over, the grid still empty: every ray skipped
    out = f.render_integral(rays, torch.tensor([0.2, 0.4, 0.6]))
    assert out["evals_per_ray_actual"].item() == 0.0
    torch.testing.assert_close(out["rgb"], torch.tensor([[0.2, 0.4, 0.6]]).expand(12, 3))
    # uniform posts (sampler off) are never carved
    off = f.render_integral(rays, 1.0, FieldRenderOptions(use_sampler=False))
    assert off["evals_per_ray_actual"].item() == pytest.approx(9 * 2)
    assert f.flops_per_ray() == f.flops_per_ray(FieldRenderOptions(use_sampler=False))


def test_bad_settings():
    from autoint_cli.config import ConfigValueError

    bad = (
        {"resolution": 1},
        {"fraction": 0.0},
        {"bins": 0},
        {"every": 0},
        {"decay": 1.5},
        {"samples": 2000},
        {"floor": 0.0},
        {"threshold": -0.1},
        {"span_end": 0.4},
        {"span_end": 1.1},
    )
    for kw in bad:
        with pytest.raises(ConfigValueError):
            GridConfig(**kw).validate()


def test_train_resume_and_eval_end_to_end(written, tmp_path):
    """4 steps at once equal 2 + 2 after a resume (weights and grid); eval scores the run."""
    sets = [
        f"data.path={written['root'] / 'blender'}",
        *TINY,
        "field.sampler.kind=grid",
        "field.sampler.resolution=6",
        "field.sampler.warmup=2",
        "train.lr_decay_steps=100",  # the schedule must not depend on train.steps
        "train.steps=4",
    ]
    flags = [x for s in sets for x in ("--set", s)]
    once, twice = tmp_path / "once", tmp_path / "twice"
    assert main(["train", "--run-dir", str(once), *flags]) == 0
    assert main(["train", "--run-dir", str(twice), *flags, "--set", "train.steps=2"]) == 0
    assert main(["train", "--run-dir", str(twice), *flags]) == 0
    a, b = (load_latest(r, map_location="cpu")[1]["model"] for r in (once, twice))
    assert a.keys() == b.keys() and "sampler.density.grid" in a
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert int(a["sampler.density.steps"]) == 4 and bool(a["sampler.density.fitted"])
    assert a["sampler.density.grid"].max() > 0  # the passes reached the grid
    out = tmp_path / "eval"
    assert main(["eval", str(once), "--lpips", "none", "--out", str(out)]) == 0
    views, scenes, _ = read_metrics_json(out / "metrics.json")
    assert len(views) == 2 and math.isfinite(scenes[0].psnr) and scenes[0].psnr > 0
