"""The occupancy sampler: occupancy from the field's density, marching through occupied cells,
early termination, NeRF with one network at the marched points, AutoInt's posts across the
occupied length, and both models through the CLI."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import yaml
from torch import nn

from autoint_cli.cli.main import main
from autoint_cli.config import ConfigValueError
from autoint_cli.evaluation import read_metrics_json
from autoint_cli.rays import Rays
from autoint_cli.render.model import RenderOptions
from autoint_cli.render.nerf import Nerf, NerfConfig
from autoint_cli.render.samplers.occupancy import OccupancyConfig, OccupancySampler
from autoint_cli.render.samplers.occupancy_grid import OccupancyGrid, compact, occupied_posts
from autoint_cli.training.checkpoint import load_latest

from .test_render_nerf import TINY as NERF_TINY
from .test_training import TINY

BOX = torch.tensor([[-1.0] * 3, [1.0] * 3])
INNER = 0.25  # the dense cube [-0.25, 0.25]³: the 8 central cells of an 8³ grid of BOX


def cube_density(x, value=50.0):
    """σ = value inside the central cube, 0 elsewhere."""
    return (x.abs().amax(-1) < INNER).to(x.dtype) * value


class CubeNet(nn.Module):
    """A NeRF network with a known answer: raw σ of the cube, colour logits from the position."""

    def forward(self, x, d):
        sigma = cube_density(x) - 1.0  # relu: 0 outside, 49 inside
        return torch.cat([sigma[:, None], 3 * x + d[:, :1]], -1)


def fitted_grid(resolution=8, steps=64, **kw) -> OccupancyGrid:
    grid = OccupancyGrid(OccupancyConfig(resolution=resolution, steps=steps, **kw))
    grid.set_bounds(BOX)
    gen = torch.Generator().manual_seed(0)
    for _ in range(4):  # warm-up updates: every cell
        grid.update(cube_density, gen)
    return grid


def rays_through(origins, directions, far=10.0) -> Rays:
    o, d = torch.tensor(origins), torch.tensor(directions)
    n = len(o)
    return Rays(o, d, torch.zeros(n), torch.full((n,), far), torch.zeros(n, 6))


def test_the_grid_marks_a_known_box_occupied_and_the_rest_empty():
    grid = fitted_grid()
    expected = torch.zeros(8, 8, 8, dtype=torch.bool)
    expected[3:5, 3:5, 3:5] = True
    assert torch.equal(grid.occupied.view(8, 8, 8), expected)
    step = math.sqrt(12) / 64  # the box's diagonal / steps
    assert grid.step == pytest.approx(step)
    assert grid.ema.view(8, 8, 8)[3:5, 3:5, 3:5].min().item() == pytest.approx(50 * step)


def test_a_fresh_grid_is_all_occupied_and_density_that_moves_is_followed():
    grid = OccupancyGrid(OccupancyConfig(resolution=4, decay=0.5, warmup=10**6))
    grid.set_bounds(BOX)
    assert bool(grid.occupied.all())
    gen = torch.Generator().manual_seed(1)
    grid.update(lambda x: (x[:, 0] < 0).float() * 10, gen)
    left = torch.zeros(4, 4, 4, dtype=torch.bool)
    left[:2] = True
    assert torch.equal(grid.occupied.view(4, 4, 4), left)
    for _ in range(20):  # the density moved: the old cells decay below the new ones' level
        grid.update(lambda x: (x[:, 0] > 0).float() * 10, gen)
    assert torch.equal(grid.occupied.view(4, 4, 4), ~left)


def test_after_the_warm_up_an_update_visits_a_share_of_the_cells():
    grid = OccupancyGrid(OccupancyConfig(resolution=4, warmup=32, every=16))
    grid.set_bounds(BOX)
    gen = torch.Generator().manual_seed(1)
    assert len(grid.cells_to_update(gen)) == 64  # updates 0 and 1 are in the warm-up
    grid.updates += 2
    assert len(grid.cells_to_update(gen)) == 2 * (64 // 4)  # a quarter, plus as many occupied


def test_a_ray_through_empty_space_gets_no_samples():
    grid = fitted_grid()
    rays = rays_through([[-3.0, 0.9, 0.0], [-3.0, 0.0, 0.0]], [[1.0, 0, 0], [1.0, 0, 0]])
    t0, t1, valid = grid.march(rays)
    assert not bool(valid[0].any())
    x0, x1 = -3 + t0[1][valid[1]], -3 + t1[1][valid[1]]  # only across the cube's cells
    assert x0.min().item() >= -0.25 - grid.step and x1.max().item() <= 0.25 + grid.step
    assert torch.allclose(t1[1][valid[1]] - t0[1][valid[1]], torch.tensor(grid.step))
    # the sampler empties that ray (no network call) and keeps the other across the cube
    sampler = OccupancySampler(OccupancyConfig(points="march", resolution=8, steps=64), 63)
    sampler.grid.load_state_dict(grid.state_dict())
    narrowed = sampler.narrow(rays)
    assert narrowed.far[0] == narrowed.near[0]
    assert -3 + narrowed.near[1].item() == pytest.approx(x0.min().item())
    samples = sampler.sample(narrowed[1:])
    assert int(samples.valid.sum()) == int(valid[1].sum()) and samples.stop == 1e-4


def test_marching_a_fresh_grid_is_dense_fixed_step_sampling():
    grid = OccupancyGrid(OccupancyConfig(resolution=2, steps=8))
    grid.set_bounds(BOX)
    rays = rays_through([[-3.0, 0.1, 0.2]], [[2.0, 0, 0]])  # ‖d‖ = 2: the step in t halves
    t0, t1, valid = grid.march(rays)
    step_t = math.sqrt(12) / 8 / 2
    n = math.ceil(1.0 / step_t)  # the box spans t ∈ [1, 2]
    assert int(valid.sum()) == n
    assert t0[0, 0].item() == pytest.approx(1.0)
    assert t1[0, n - 1].item() == pytest.approx(2.0)  # the last step ends at the box's face


def cube_nerf(grid: OccupancyGrid | None, stop=1e-4, steps=256) -> Nerf:
    cfg = NerfConfig(width=8, layers=3, skip=0, direction_bands=0)
    cfg.sampler = OccupancyConfig(resolution=8, steps=steps, stop=stop)
    model = Nerf(cfg)
    model.coarse = CubeNet()
    model.sampler.grid.set_bounds(BOX)
    if grid is not None:
        model.sampler.grid.load_state_dict(grid.state_dict())
    return model


def camera_rays(n=256, seed=2) -> Rays:
    gen = torch.Generator().manual_seed(seed)
    o = torch.tensor([[0.0, 0.0, -3.0]]).expand(n, 3).clone()
    target = (torch.rand(n, 3, generator=gen) - 0.5) * torch.tensor([0.8, 0.8, 0.0])
    return Rays(o, target - o, torch.zeros(n), torch.full((n,), 2.0), torch.zeros(n, 6))


def test_nerf_with_the_grid_renders_dense_sampling_of_the_same_field_where_the_grid_is_exact():
    rays = camera_rays()
    dense = cube_nerf(None, stop=0.0)  # all occupied, no early termination: every step
    reference = dense.render(rays, torch.ones(3))
    model = cube_nerf(fitted_grid(steps=256))
    out = model.render(rays, torch.ones(3))
    hits = reference.acc > 0.5
    assert int(hits.sum()) > 50 and int((~hits).sum()) > 50  # both kinds of rays are tested
    assert (out.rgb - reference.rgb).abs().max().item() < 1e-3  # early stop at T < 1e-4
    assert (out.acc - reference.acc).abs().max().item() < 1e-3
    # the same image from a fraction of the evaluations: the cube's cells only, opaque rays
    # stopped early; misses cost nothing
    actual, dense_actual = float(out.evals_per_ray_actual), float(reference.evals_per_ray_actual)
    assert actual < 0.2 * dense_actual
    assert model.nominal_evals == 257 and model.fine is None  # one network


def test_the_grid_learns_from_the_models_probe_and_updates_after_the_step():
    model = cube_nerf(None, steps=64)
    model.sampler.settings.every = 2
    rays = camera_rays(64)
    for _ in range(3):  # steps 0 and 2 measure (warm-up: every cell)
        model.sampler.observe(rays, model.probe)
        model.after_step()
    expected = torch.zeros(8, 8, 8, dtype=torch.bool)
    expected[3:5, 3:5, 3:5] = True
    assert torch.equal(model.sampler.grid.occupied.view(8, 8, 8), expected)
    assert int(model.sampler.grid.updates) == 2 and int(model.sampler.seen) == 3


def test_the_update_is_the_maximum_over_the_ranks():
    model = cube_nerf(None, steps=64)
    model.sampler.observe(camera_rays(64), model.probe)
    seen = []

    def all_max(t):  # another rank measured 5 everywhere
        seen.append(t.clone())
        t.copy_(torch.maximum(t, torch.full_like(t, 5.0)))

    model.after_step(all_max)
    assert len(seen) == 1 and bool((model.sampler.grid.ema >= 5.0).all())


def test_training_renders_are_differentiable_on_the_visible_points_only():
    weight = nn.Parameter(torch.tensor(1.0))

    class Scaled(CubeNet):
        def forward(self, x, d):
            raw = super().forward(x, d)
            return torch.cat([raw[:, :1] * weight, raw[:, 1:]], -1)

    model = cube_nerf(fitted_grid(steps=64), steps=64)
    model.coarse = Scaled()
    rays = rays_through([[-3.0, 0.1, 0.1], [-3.0, 0.9, 0.0]], [[1.0, 0, 0], [1.0, 0, 0]])
    out = model.render_train(rays, torch.ones(3), torch.Generator().manual_seed(0))
    out.rgb.sum().backward()
    assert weight.grad is not None and weight.grad.abs().item() > 0
    assert out.rgb[1].tolist() == pytest.approx([1.0, 1.0, 1.0])  # the miss: background


def test_compact_puts_kept_samples_first_in_order():
    t0 = torch.tensor([[0.0, 1, 2, 3], [0, 1, 2, 3]])
    keep = torch.tensor([[False, True, False, True], [False, False, False, False]])
    a, b, valid = compact(t0, t0 + 1, keep)
    assert a[0].tolist() == [1.0, 3.0]
    assert valid.tolist() == [[True, True], [False, False]]
    assert torch.equal(a[~valid], b[~valid])  # padding has zero length


def test_autoint_sections_lie_across_the_occupied_length():
    grid = fitted_grid(steps=128)
    rays = rays_through([[-3.0, 0.1, 0.1], [-3.0, 0.9, 0.0]], [[1.0, 0, 0], [1.0, 0, 0]])
    t0, t1, valid = grid.march(rays)
    posts, hit = occupied_posts(t0, t1, valid, 8)
    assert hit.tolist() == [True, False]
    x = -3 + posts[0]
    assert x[0].item() >= -0.25 - grid.step and x[-1].item() <= 0.25 + grid.step
    widths = posts[0].diff()
    assert torch.allclose(widths, widths.mean(), atol=1e-5)  # one occupied run: equal sections
    assert bool((posts[1] == posts[1, 0]).all())  # a miss: an empty interval
    sampler = OccupancySampler(OccupancyConfig(resolution=8, steps=128), 8)  # auto: AutoInt
    sampler.grid.load_state_dict(grid.state_dict())
    torch.testing.assert_close(sampler.sample(rays[:1]).t, posts[:1])


@pytest.mark.parametrize(
    "key, value",
    [("resolution", 0), ("steps", 0), ("threshold", 1.0), ("decay", 2.0), ("every", 0)],
)
def test_bad_settings_name_the_setting(key, value):
    with pytest.raises(ConfigValueError) as err:
        OccupancyConfig(**{key: value}).validate()
    assert err.value.key == key


def sets(*items):
    return [x for item in items for x in ("--set", item)]


@pytest.mark.parametrize(
    "section, tiny, points",
    [("nerf", NERF_TINY, "auto"), ("field", TINY, "auto")],
    ids=["nerf", "autoint"],
)
def test_both_models_train_resume_render_and_evaluate_with_the_grid(
    section, tiny, points, written, tmp_path
):
    run = tmp_path / section
    base = [f"data.path={written['root'] / 'blender'}", *tiny]
    base += [f"{section}.sampler.kind=occupancy", f"{section}.sampler.points={points}"]
    base += [f"{section}.sampler.resolution=8", f"{section}.sampler.every=2"]
    assert main(["train", "--run-dir", str(run), *sets(*base, "train.steps=4")]) == 0
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved[section]["sampler"]["kind"] == "occupancy"
    _, state, _ = load_latest(run)
    assert int(state["model"]["sampler.grid.updates"]) == 2  # steps 0 and 2 measured
    assert main(["train", "--run-dir", str(run), *sets("train.steps=6")]) == 0
    _, state, _ = load_latest(run)
    assert int(state["model"]["sampler.seen"]) == 6
    assert main(["render", str(run), "--split", "test", "--limit", "1", "--save-float"]) == 0
    rgb = np.load(run / "renders" / "test" / "rgb_000.npy", allow_pickle=False)
    assert rgb.min() >= 0.0 and rgb.max() <= 1.0
    out = tmp_path / f"{section}_eval"
    assert main(["eval", str(run), "--lpips", "none", "--out", str(out)]) == 0
    _, scenes, _ = read_metrics_json(out / "metrics.json")
    assert math.isfinite(scenes[0].psnr)


def test_keep_samples_reports_the_marched_points():
    model = cube_nerf(fitted_grid(steps=64), steps=64)
    out = model.render(camera_rays(8), torch.ones(3), RenderOptions(keep_samples=True))
    assert out.samples is not None and out.samples.shape[0] == 8
