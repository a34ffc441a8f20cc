"""AutoInt against NeRF on the built-in scene: network evaluations per ray (AutoInt N=8
< N=32 < NeRF, nominal and actual), and what box clipping and early termination cost in image
error while saving evaluations.

Early termination bound: a ray stopped with transmittance T ≤ ε renders C_stop = C_front + T·bg,
the full render is C = C_front + Σ_rest w_i·c_i + T_end·bg with Σ_rest w_i + T_end = T. All
colours lie in [0, 1], so both tails lie in [0, T] per channel and |C − C_stop| ≤ T ≤ ε.

Box clipping removes only space where the scene has no density, so for a field that is empty
outside the box it changes the image only through the new sample positions (a discretisation
change): checked with the scene's exact fields inside the NeRF renderer (tolerance 1e-2 max,
1e-3 mean, from a 2.9e-3 max / 8e-5 mean measured), and no worse against the ground truth.
"""

import numpy as np
import pytest
import torch
from torch import nn

from autoint_cli.config import load_config
from autoint_cli.data.builtin import look_at
from autoint_cli.data.procedural import ProceduralScene
from autoint_cli.evaluation.views import RenderRequest, render_split
from autoint_cli.metrics import psnr_from_mse as psnr
from autoint_cli.render.field import FieldRenderOptions
from autoint_cli.render.model import render_rays
from autoint_cli.render.nerf import Nerf, NerfConfig
from autoint_cli.render.registry import model_spec
from autoint_cli.training.config import RunConfig
from autoint_cli.training.run import scene_source
from autoint_cli.training.trainer import Trainer

TOY = [
    "field.samples_per_section=2",
    "field.width=32",
    "field.layers=3",
    "field.position_bands=4",
    "field.orientation_bands=0",
    "field.sampler.width=16",
    "field.sampler.layers=2",
    "nerf.width=32",
    "nerf.layers=3",
    "nerf.skip=1",
    "nerf.position_bands=4",
    "nerf.direction_bands=-1",
    "train.steps=30",
    "train.rays_per_step=128",
    "train.chunk=128",
    "train.lr=5e-3",
    "train.val_every=0",
    "render.chunk=4096",
    "data.aabb=scene",
]
METHODS = {
    "AutoInt N=8": ["field.n_sections=8"],
    "AutoInt N=32": ["field.n_sections=32"],
    "NeRF": ["model=nerf"],
}
WIDE = look_at((5.0, 0.0, 2.0), (0, 0, 0), (0, 0, 1))  # box covers part of the view only


def config(scene_dir, *extra):
    return load_config(RunConfig, None, [f"data.path={scene_dir}", *TOY, *extra])


@pytest.fixture(scope="module")
def trained(written, tmp_path_factory):
    """Each method trained for 30 toy steps on the built-in scene (box clipping on)."""
    out = {}
    for name, extra in METHODS.items():
        cfg = config(written["root"] / "blender", *extra)
        source = scene_source(cfg)
        trainer = Trainer(cfg, tmp_path_factory.mktemp("run"), source, torch.device("cpu"))
        trainer.fit()
        out[name] = (cfg, source, trainer.model.eval())
    return out


def test_evaluations_per_ray_order_autoint_8_32_then_nerf(trained, tmp_path):
    rows = {}
    for name, (cfg, source, model) in trained.items():
        res = render_split(
            model,
            source,
            RenderRequest.for_run(cfg, "test", write=False),
            tmp_path,
            torch.device("cpu"),
        )
        s = res.stats
        mse = np.mean([np.mean((a - b) ** 2) for a, b in zip(res.rgb, res.gt, strict=True)])
        rows[name] = (s["evals_per_ray"], s["evals_per_ray_actual"], psnr(mse))
        wide = render_rays(
            model,
            source.pose_rays(WIDE),
            source.background,
            4096,
            model_spec(cfg.model).options(cfg),
        )
        print(
            f"{name:13s} nominal {rows[name][0]:4d} actual {rows[name][1]:7.2f} "
            f"(wide view {wide.evals_per_ray_actual:7.2f}) PSNR {rows[name][2]:.2f}"
        )
    nominal = [rows[n][0] for n in METHODS]
    actual = [rows[n][1] for n in METHODS]
    assert nominal == [9 * 2 + 1, 33 * 2 + 1, 64 + 64 + 128]
    assert actual[0] < actual[1] < actual[2]
    assert all(a <= n for a, n in zip(actual, nominal, strict=True))


def _opaque(model):
    """The same field with 50× the density: the opaque surfaces that toy training is too short
    to learn (relu(ΔΦσ) scales with the last layer of the σ network)."""
    last = [m for m in model.nets[0].modules() if hasattr(m, "weight")][-1]
    with torch.no_grad():
        last.weight.mul_(50.0)
        last.bias.mul_(50.0)
    return model


@pytest.mark.parametrize("eps", [1e-4, 1e-2])
def test_early_termination_error_is_below_the_threshold(trained, eps):
    cfg, source, model = trained["AutoInt N=32"]
    rays, _ = source.view("test", 0)
    bg = source.background
    opaque = type(model)(model.cfg).eval()
    opaque.load_state_dict(model.state_dict())
    for field in (model, _opaque(opaque)):
        full = render_rays(field, rays, bg, 4096)
        stop = render_rays(field, rays, bg, 4096, FieldRenderOptions(early_stop=eps, stop_group=8))
        delta = (full.rgb - stop.rgb).abs().max().item()
        assert delta <= eps + 1e-6  # the bound derived in the module docstring
        assert full.evals_per_ray_actual == full.evals_per_ray == 67
        assert stop.evals_per_ray_actual <= 67
    print(f"eps {eps:g}: max |Δrgb| {delta:.2e}, evals/ray 67 → {stop.evals_per_ray_actual:.1f}")
    assert stop.evals_per_ray_actual < 0.8 * 67  # the opaque field stops most rays early


class SceneFields(nn.Module):
    """The built-in scene's exact σ and colour in the NeRF MLP's place (no density outside
    its box by construction)."""

    def __init__(self):
        super().__init__()
        self.scene = ProceduralScene()

    def forward(self, x, d):
        sigma, color = self.scene.fields(x)
        return torch.cat([sigma.unsqueeze(-1), color], -1)


def test_box_clipping_keeps_the_image_of_a_field_empty_outside_the_box(written):
    model = Nerf(NerfConfig(width=4, layers=1, skip=0))
    model.coarse = model.fine = SceneFields()
    renders = {}
    for aabb in ("null", "scene"):
        cfg = config(written["root"] / "blender", f"data.aabb={aabb}")
        source = scene_source(cfg)
        rays, image = source.view("test", 0)
        renders[aabb] = (
            render_rays(model, rays, source.background, 4096),
            render_rays(model, source.pose_rays(WIDE), source.background, 4096),
            image.view(-1, 3),
        )
    (full, full_wide, gt), (clip, clip_wide, _) = renders["null"], renders["scene"]
    for a, b in ((full, clip), (full_wide, clip_wide)):
        delta = (a.rgb - b.rgb).abs()
        assert delta.max() < 1e-2 and delta.mean() < 1e-3
    err_full, err_clip = ((r.rgb - gt).abs().mean().item() for r in (full, clip))
    assert err_clip <= err_full + 1e-4
    # every test-view ray hits the ±1.3 box; from the wide view many miss: background, 0 evals
    assert clip.evals_per_ray_actual == full.evals_per_ray_actual == 256
    assert clip_wide.evals_per_ray_actual < 0.8 * 256
    print(
        f"box: test view max |Δrgb| {(full.rgb - clip.rgb).abs().max():.1e}, wide view "
        f"evals/ray 256 → {clip_wide.evals_per_ray_actual:.1f}"
    )


def test_box_clipping_saves_autoint_evaluations_on_misses(trained):
    cfg, source, model = trained["AutoInt N=8"]
    rays = source.pose_rays(WIDE)
    out = render_rays(model, rays, source.background, 4096)
    miss = rays.far <= rays.near
    assert 0.2 < miss.float().mean() < 0.9
    assert torch.equal(out.rgb[miss], source.background.expand(int(miss.sum()), 3))
    assert out.evals_per_ray_actual == pytest.approx(19 * (1 - miss.float().mean().item()))
