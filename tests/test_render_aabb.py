"""Ray–box slab intersection against hand-computed cases, and rendering only the rays that hit."""

import math

import numpy as np
import pytest
import torch

from autoint_cli.rays import Rays, ray_box
from autoint_cli.render.aabb import render_hits

BOX = torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])


def clip(origin, direction, near=0.0, far=10.0, box=BOX):
    o, d = torch.tensor([origin], dtype=torch.float32), torch.tensor([direction])
    lo, hi = ray_box(o, d.float(), box, torch.tensor([near]), torch.tensor([far]))
    return lo.item(), hi.item()


@pytest.mark.parametrize(
    "origin, direction, near, far, expected",
    [
        ((-3, 0, 0), (1, 0, 0), 0, 10, (2, 4)),  # straight through along x
        ((-3, 0.5, 0.5), (1, 0, 0), 0, 10, (2, 4)),  # parallel to y and z slabs, inside them
        ((-3, 1, 0), (1, 0, 0), 0, 10, (2, 4)),  # along a face: closed slabs count it in
        ((-3, 0, 0), (2, 0, 0), 0, 10, (1, 2)),  # t in units of |d|
        ((0, 0, 0), (0, 0, 1), 0, 10, (0, 1)),  # starting inside: keeps near
        ((0, 0, 0), (0, 0, 1), 0.5, 10, (0.5, 1)),  # inside, near already past the entry
        ((-3, 0, 0), (1, 0, 0), 0, 3, (2, 3)),  # far inside the box
        ((0.5, 0, 0), (-1, 0, 0), 0, 10, (0, 1.5)),  # negative direction component
        ((1, 2, 3), (-1, -2, -3), 0, 10, (2 / 3, 4 / 3)),  # oblique: y and z slabs bind
    ],
)
def test_hits(origin, direction, near, far, expected):
    assert clip(origin, direction, near, far) == pytest.approx(expected, abs=1e-6)


def test_diagonal_ray_enters_at_the_corner_edge():
    s = 1 / math.sqrt(2)
    lo, hi = clip((-3, -3, 0), (s, s, 0))
    assert (lo, hi) == pytest.approx((2 * math.sqrt(2), 4 * math.sqrt(2)), rel=1e-6)


@pytest.mark.parametrize(
    "origin, direction, near, far",
    [
        ((-3, 2, 0), (1, 0, 0), 0, 10),  # parallel to the y slab, outside it
        ((3, 0, 0), (1, 0, 0), 0, 10),  # box behind the ray
        ((-3, 0, 0), (1, 0, 0), 5, 10),  # interval starts after the exit
        ((-3, 0, 0), (1, 0, 0), 0, 1.5),  # interval ends before the entry
        ((-3, 0, 0), (1, 1.1, 0), 0, 10),  # passes beside an edge
        ((-2, 0, 0), (1, -1, 0), 0, 10),  # touches an edge only: empty
    ],
)
def test_misses_get_an_empty_interval_at_near(origin, direction, near, far):
    lo, hi = clip(origin, direction, near, far)
    assert lo == hi == pytest.approx(near)


def test_batched_rays_and_an_off_centre_box():
    box = torch.tensor([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0]])
    o = torch.tensor([[0.0, 3.0, 4.0], [1.5, 3.0, 0.0], [0.0, 0.0, 0.0]])
    d = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    lo, hi = ray_box(o, d, box, torch.zeros(3), torch.full((3,), 10.0))
    assert lo.tolist() == pytest.approx([1.0, 3.0, 0.0])
    assert hi.tolist() == pytest.approx([2.0, 6.0, 0.0])


def _rays(n: int, near, far) -> Rays:
    return Rays(torch.zeros(n, 3), torch.ones(n, 3), near, far, torch.zeros(n, 6))


def test_render_hits_calls_the_model_on_hits_only_and_fills_misses_with_background():
    calls = []
    weight = torch.tensor(2.0, requires_grad=True)

    def render(rays, background):
        calls.append(len(rays))
        rgb = weight * rays.far.unsqueeze(-1).expand(-1, 3)
        return {
            "rgb": rgb,
            "acc": torch.ones(len(rays)),
            "negative_sections": torch.tensor(3),
            "evals_per_ray_actual": torch.tensor(10.0),
        }

    near = torch.zeros(4)
    far = torch.tensor([1.0, 0.0, 2.0, 0.0])  # rays 1 and 3 are empty
    bg = torch.tensor([0.25, 0.5, 1.0])
    out = render_hits(render, _rays(4, near, far), bg)
    assert calls == [2]
    assert out["rgb"][[1, 3]].tolist() == [bg.tolist()] * 2
    assert out["rgb"][[0, 2], 0].tolist() == [2.0, 4.0]
    assert out["acc"].tolist() == [1.0, 0.0, 1.0, 0.0]
    assert out["negative_sections"].item() == 3
    assert out["evals_per_ray_actual"].item() == pytest.approx(5.0)  # misses count 0
    out["rgb"].sum().backward()
    assert weight.grad.item() == pytest.approx(3 * (1.0 + 2.0))


def test_render_hits_with_no_hits_costs_nothing():
    def render(rays, background):
        return {"rgb": torch.zeros(len(rays), 3), "evals_per_ray_actual": torch.tensor(7.0)}

    out = render_hits(render, _rays(3, torch.ones(3), torch.ones(3)), None)
    assert out["rgb"].abs().sum() == 0 and out["evals_per_ray_actual"].item() == 0.0


def test_aabb_config_values_and_errors():
    from autoint_cli.config import load_config
    from autoint_cli.errors import UserError
    from autoint_cli.training.config import RunConfig

    box = load_config(RunConfig, None, ["data.aabb=[[-1, -2, -3], [1, 2, 3]]"]).data.aabb
    assert box == [[-1.0, -2.0, -3.0], [1.0, 2.0, 3.0]]
    for bad, why in [
        ("[[0, 0], [1, 1]]", "xmin"),
        ("[[1, 0, 0], [0, 1, 1]]", "min corner"),
        ("guess", "scene or estimate"),
    ]:
        with pytest.raises(UserError, match=f"key 'data.aabb'.*{why}"):
            load_config(RunConfig, None, [f"data.aabb={bad}"])


def test_scene_and_estimated_boxes_of_the_builtin_scene(written):
    from autoint_cli.config import load_config
    from autoint_cli.data.procedural import ProceduralScene
    from autoint_cli.training.config import RunConfig
    from autoint_cli.training.run import scene_source

    root = written["root"] / "blender"
    src = scene_source(load_config(RunConfig, None, [f"data.path={root}", "data.aabb=scene"]))
    assert src.box.flatten().tolist() == pytest.approx([-1.3] * 3 + [1.3] * 3)
    est = scene_source(load_config(RunConfig, None, [f"data.path={root}", "data.aabb=estimate"]))
    # conservative: holds every primitive's core (centre ± size); 6 views at 32 px carve loosely
    scene = ProceduralScene()
    for p in scene.primitives:
        c, r = torch.tensor(p.center), float(np.max(p.size))
        assert (est.box[0] <= c - r).all() and (c + r <= est.box[1]).all()
    assert (est.box[1] - est.box[0]).max() < 2 * 4.0  # far tighter than the camera sphere
    rays, _ = est.view("test", 0)
    assert (rays.near >= 2.0).all() and (rays.far <= 6.0).all() and (rays.far > rays.near).any()


def test_estimate_needs_alpha_and_world_rays(written):
    from autoint_cli.config import load_config
    from autoint_cli.errors import UserError
    from autoint_cli.training.config import RunConfig
    from autoint_cli.training.run import scene_source

    for fmt, match in (("llff", "not a Blender scene"), ("deepvoxels", "not a Blender scene")):
        cfg = load_config(
            RunConfig, None, [f"data.path={written['root'] / fmt}", "data.aabb=estimate"]
        )
        with pytest.raises(UserError, match=match):
            scene_source(cfg)
    cfg = load_config(RunConfig, None, [f"data.path={written['root'] / 'llff'}", "data.aabb=scene"])
    with pytest.raises(UserError, match="data.aabb"):
        scene_source(cfg)
