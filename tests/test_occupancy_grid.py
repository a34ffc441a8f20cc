"""The occupancy grid: occupancy from the field's density, marching through occupied cells,
early termination, and AutoInt's posts across the occupied length."""

from __future__ import annotations

import math

import pytest
import torch

from autoint_cli.rays import Rays
from autoint_cli.render.occupancy import (
    OccupancyGrid,
    OccupancySettings,
    compact,
    occupied_posts,
    render_marched,
)

BOX = torch.tensor([[-1.0] * 3, [1.0] * 3])
INNER = 0.25  # the dense cube [-0.25, 0.25]³: the 8 central cells of an 8³ grid of BOX


def cube_density(x, value=50.0):
    """σ = value inside the central cube, 0 elsewhere."""
    return (x.abs().amax(-1) < INNER).to(x.dtype) * value


def cube_field(x, d):
    """σ of the cube and a colour that varies with position (so quadrature errors show)."""
    return cube_density(x), torch.sigmoid(torch.cat([x, x[:, :1] * d[:, :1]], -1)[:, :3] * 3)


def fitted_grid(resolution=8, steps=64, **kw) -> OccupancyGrid:
    grid = OccupancyGrid(OccupancySettings(resolution=resolution, steps=steps, **kw))
    grid.set_bounds(BOX)
    gen = torch.Generator().manual_seed(0)
    for _ in range(4):  # warm-up updates: every cell
        grid.update(cube_density, gen)
    return grid


def rays_through(origins, directions) -> Rays:
    o, d = torch.tensor(origins), torch.tensor(directions)
    n = len(o)
    return Rays(o, d, torch.zeros(n), torch.full((n,), 10.0), torch.zeros(n, 6))


def test_the_grid_marks_a_known_box_occupied_and_the_rest_empty():
    grid = fitted_grid()
    occupied = grid.occupied.view(8, 8, 8)
    expected = torch.zeros(8, 8, 8, dtype=torch.bool)
    expected[3:5, 3:5, 3:5] = True
    assert torch.equal(occupied, expected)
    # the EMA holds σ·step in the dense cells
    step = math.sqrt(12) / 64
    assert grid.step == pytest.approx(step)
    assert grid.ema.view(8, 8, 8)[3:5, 3:5, 3:5].min().item() == pytest.approx(50 * step)


def test_a_fresh_grid_is_all_occupied_and_density_that_moves_is_followed():
    grid = OccupancyGrid(OccupancySettings(resolution=4, decay=0.5, warmup=10**6))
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
    grid = OccupancyGrid(OccupancySettings(resolution=4, warmup=32, every=16))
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
    # the ray through the centre: samples only across the cube's cells, x ∈ [−0.25, 0.25]
    x0, x1 = -3 + t0[1][valid[1]], -3 + t1[1][valid[1]]
    assert x0.min().item() >= -0.25 - grid.step and x1.max().item() <= 0.25 + grid.step
    assert torch.allclose(t1[1][valid[1]] - t0[1][valid[1]], torch.tensor(grid.step))
    # rays that miss the box get nothing either
    miss = grid.march(rays_through([[-3.0, 5.0, 0.0]], [[1.0, 0, 0]]))[2]
    assert miss.numel() == 0 or not bool(miss.any())


def test_marching_with_a_fresh_grid_is_dense_fixed_step_sampling():
    grid = OccupancyGrid(OccupancySettings(resolution=2, steps=8))
    grid.set_bounds(BOX)
    rays = rays_through([[-3.0, 0.1, 0.2]], [[2.0, 0, 0]])  # ‖d‖ = 2: the step in t halves
    t0, t1, valid = grid.march(rays)
    step_t = math.sqrt(12) / 8 / 2
    n = math.ceil(1.0 / step_t)  # the box spans t ∈ [1, 2]
    assert int(valid.sum()) == n
    assert t0[0, 0].item() == pytest.approx(1.0)
    assert t1[0, n - 1].item() == pytest.approx(2.0)  # the last step ends at the box's face


def test_render_matches_dense_sampling_of_the_same_field_where_the_grid_is_exact():
    gen = torch.Generator().manual_seed(2)
    o = torch.tensor([[0.0, 0.0, -3.0]]).expand(256, 3).clone()
    target = (torch.rand(256, 3, generator=gen) - 0.5) * torch.tensor([0.8, 0.8, 0.0])
    d = target - o
    rays = Rays(o, d, torch.zeros(256), torch.full((256,), 2.0), torch.zeros(256, 6))
    dense = OccupancyGrid(OccupancySettings(resolution=8, steps=256, stop=0.0))
    dense.set_bounds(BOX)  # all occupied, no early termination: plain fixed-step quadrature
    reference = render_marched(dense, rays, cube_field, torch.ones(3))
    grid = fitted_grid(steps=256)
    out = render_marched(grid, rays, cube_field, torch.ones(3))
    hits = reference["acc"] > 0.5
    assert int(hits.sum()) > 50 and int((~hits).sum()) > 50  # both kinds of rays are tested
    assert (out["rgb"] - reference["rgb"]).abs().max().item() < 1e-3  # early stop: T < 1e-4
    assert (out["acc"] - reference["acc"]).abs().max().item() < 1e-3
    # far fewer evaluations: only the cube's cells, and opaque rays stop early
    assert out["evals_per_ray_actual"].item() < 0.25 * reference["evals_per_ray_actual"].item()
    # training's two passes (density without gradients, then the visible samples) agree too
    trained = render_marched(grid, rays, cube_field, torch.ones(3), density=cube_density)
    assert (trained["rgb"] - out["rgb"]).abs().max().item() < 2e-4  # both stop at T < 1e-4


def test_training_render_is_differentiable_on_visible_samples_only():
    weight = torch.tensor(1.0, requires_grad=True)

    def field(x, d):
        sigma, rgb = cube_field(x, d)
        return sigma * weight, rgb

    grid = fitted_grid(steps=64)
    rays = rays_through([[-3.0, 0.1, 0.1], [-3.0, 0.9, 0.0]], [[1.0, 0, 0], [1.0, 0, 0]])
    out = render_marched(grid, rays, field, torch.ones(3), density=cube_density)
    out["rgb"].sum().backward()
    assert weight.grad is not None and weight.grad.abs().item() > 0
    assert out["rgb"][1].tolist() == pytest.approx([1.0, 1.0, 1.0])  # the miss: background


def test_compact_puts_kept_samples_first_in_order():
    t0 = torch.tensor([[0.0, 1, 2, 3], [0, 1, 2, 3]])
    keep = torch.tensor([[False, True, False, True], [False, False, False, False]])
    a, b, valid = compact(t0, t0 + 1, keep)
    assert a[0].tolist() == [1.0, 3.0]
    assert valid.tolist() == [[True, True], [False, False]]
    assert torch.equal(a[~valid], b[~valid])  # padding has zero length


def test_occupied_posts_put_every_section_across_the_occupied_length():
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


def test_the_grid_travels_in_a_state_dict():
    grid = fitted_grid()
    copy = OccupancyGrid(OccupancySettings(resolution=8, steps=64))
    copy.load_state_dict(grid.state_dict())
    assert torch.equal(copy.occupied, grid.occupied) and int(copy.updates) == 4
    assert torch.equal(copy.bounds, grid.bounds)


@pytest.mark.parametrize(
    "key, value",
    [("resolution", 0), ("steps", 0), ("threshold", 1.0), ("decay", 2.0), ("every", 0)],
)
def test_bad_settings_name_the_setting(key, value):
    settings = OccupancySettings(**{key: value})
    with pytest.raises(ValueError, match=key):
        settings.validate(ValueError)
