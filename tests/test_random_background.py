"""``train.random_background``: training pixels over a random colour per ray (Blender scenes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from autoint_cli.cli.main import main
from autoint_cli.config import load_config
from autoint_cli.data.scene import Intrinsics, SceneData
from autoint_cli.errors import UserError
from autoint_cli.rays import Rays, SceneRaySource
from autoint_cli.render.aabb import render_hits
from autoint_cli.training.checkpoint import load_latest
from autoint_cli.training.config import RunConfig
from autoint_cli.training.run import scene_source

from .test_training import TINY


def flat_scene(colour, alpha, background="white", views=3):
    """``views`` 4×5 views of one straight colour [3] at alpha ``alpha`` per view [views],
    composited on ``background`` as the loaders do; view 0 is the test view."""
    h, w = 4, 5
    c = np.asarray(colour, np.float32)
    a = np.asarray(alpha, np.float32)[:, None, None, None] * np.ones((views, h, w, 1), np.float32)
    base = 1.0 if background == "white" else 0.0
    images = c * a + base * (1 - a)
    poses = np.repeat(np.eye(4, dtype=np.float32)[None], views, 0)
    poses[:, 2, 3] = 4.0
    scene = SceneData(
        images=images,
        poses=poses,
        intrinsics=[Intrinsics(5.0, 5.0, w / 2, h / 2, h, w)] * views,
        near=2.0,
        far=6.0,
        splits={"train": np.arange(1, views), "test": np.arange(1)},
        source=Path("flat"),
        format="blender",
        background=background,
    )
    return scene, a[..., 0]


@pytest.mark.parametrize("background", ["white", "black"])
def test_pixels_are_composited_over_each_rays_random_colour(background):
    """Views 1 and 2 (train) have alpha 0.25 and 1: each target is c·a + u·(1 − a) for the
    ray's own colour u, whatever the scene's background; u is uniform in [0, 1)³, drawn from
    the generator (the same seed: the same rays and colours)."""
    colour = [0.2, 0.5, 0.9]
    scene, alpha = flat_scene(colour, [0.5, 0.25, 1.0], background)
    source = SceneRaySource(scene, alpha=alpha)
    rays, rgb, bg = source.sample(512, torch.Generator().manual_seed(0))
    assert rgb.shape == bg.shape == (512, 3) and len(rays) == 512
    c = torch.tensor(colour)
    over_quarter = 0.25 * c + 0.75 * bg
    quarter = (rgb - over_quarter).abs().amax(-1) < 1e-6
    opaque = (rgb - c).abs().amax(-1) < 1e-6
    assert bool((quarter | opaque).all()) and 100 < int(quarter.sum()) < 412  # both views drawn
    assert float(bg.min()) >= 0 and float(bg.max()) < 1 and 0.4 < float(bg.mean()) < 0.6
    assert len(torch.unique(bg[:, 0])) == 512  # one colour per ray
    again = source.sample(512, torch.Generator().manual_seed(0))
    assert torch.equal(again[1], rgb) and torch.equal(again[2], bg)
    # whole views keep the scene's background: what evaluation compares against
    torch.testing.assert_close(source.view_image("test", 0), torch.as_tensor(scene.images[0]))
    # without alpha: the scene's own background and its pixels
    plain = SceneRaySource(scene).sample(8, torch.Generator().manual_seed(0))
    assert plain[2] is None if background == "black" else torch.equal(plain[2], torch.ones(3))


def test_render_hits_gives_each_ray_its_own_background():
    """A miss renders its own background colour; the hits' render gets theirs, in order."""
    n = 5
    rays = Rays(
        torch.zeros(n, 3),
        torch.tensor([[0.0, 0, 1]]).expand(n, 3),
        torch.full((n,), 2.0),
        torch.tensor([6.0, 2, 6, 2, 6]),  # rays 1 and 3 are empty
        torch.zeros(n, 6),
    )
    bg = torch.arange(3 * n, dtype=torch.float32).reshape(n, 3)
    seen = []

    def render(hit_rays, background):
        seen.append(background)
        return {"rgb": background * 0.5 + 0.5 * 0.1}  # half the light reaches the background

    out = render_hits(render, rays, bg)
    torch.testing.assert_close(seen[0], bg[[0, 2, 4]])
    torch.testing.assert_close(out["rgb"][[1, 3]], bg[[1, 3]])
    torch.testing.assert_close(out["rgb"][[0, 2, 4]], bg[[0, 2, 4]] * 0.5 + 0.05)


def test_random_background_needs_alpha_masks(written, tmp_path):
    """An LLFF scene has no alpha: a one-line error naming the scene and what to do."""
    sets = [f"data.path={written['root'] / 'llff'}", "train.random_background=true"]
    cfg = load_config(RunConfig, None, sets)
    with pytest.raises(UserError, match="not a Blender scene .* set it to false"):
        scene_source(cfg)
    assert not scene_source(cfg, training=False).random_background  # evaluation needs none


def test_trains_and_resumes_exactly_on_a_blender_scene(written, tmp_path):
    """4 steps at once equal 2 + 2 after a resume (the colours come from the checkpointed
    generator), and differ from a run on the white background."""
    sets = [f"data.path={written['root'] / 'blender'}", *TINY, "train.steps=4"]
    sets.append("train.lr_decay_steps=100")  # the schedule must not depend on train.steps
    flags = [x for s in sets for x in ("--set", s)]
    random = ["--set", "train.random_background=true"]
    once, twice, white = tmp_path / "once", tmp_path / "twice", tmp_path / "white"
    assert main(["train", "--run-dir", str(once), *flags, *random]) == 0
    assert main(["train", "--run-dir", str(twice), *flags, *random, "--set", "train.steps=2"]) == 0
    assert main(["train", "--run-dir", str(twice), *flags, *random]) == 0
    assert main(["train", "--run-dir", str(white), *flags]) == 0
    a, b, c = (load_latest(r, map_location="cpu")[1]["model"] for r in (once, twice, white))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)
