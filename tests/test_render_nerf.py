"""The NeRF baseline: inverse-CDF sampling, shapes and evaluation counts, training through the
real Trainer (coarse + fine loss), rendering through render_split, config errors."""

import pytest
import torch

from autoint_cli.config import load_config
from autoint_cli.errors import UserError
from autoint_cli.render.field import Rays
from autoint_cli.render.nerf import Nerf, NerfConfig, sample_pdf
from autoint_cli.training.config import RunConfig
from autoint_cli.training.run import scene_source
from autoint_cli.training.trainer import Trainer, build_field
from autoint_cli.training.views import render_split

SMALL = dict(width=16, layers=3, skip=2, position_bands=3, direction_bands=1)
TINY = [
    "model=nerf",
    "nerf.width=32",
    "nerf.layers=3",
    "nerf.skip=2",
    "nerf.position_bands=4",
    "nerf.direction_bands=-1",
    "nerf.coarse_samples=16",
    "nerf.fine_samples=16",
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


def test_mlp_skip_and_view_input_shapes():
    model = Nerf(NerfConfig(**SMALL))
    assert model.coarse.trunk[2].in_features == 16 + 3 * (1 + 2 * 3)  # skip re-enters at 2
    assert model.coarse.view.in_features == 16 + 3 * (1 + 2 * 1)
    no_view = Nerf(NerfConfig(**{**SMALL, "direction_bands": -1}))
    assert not hasattr(no_view.coarse, "view")


def test_render_outputs_and_evaluation_counts():
    model = Nerf(NerfConfig(**SMALL))
    out = model.render(make_rays(10), torch.ones(3))
    assert out["rgb"].shape == (10, 3) and out["depth"].shape == (10,)
    assert out["acc"].shape == (10,) and out["negative_sections"].item() == 0
    assert out["evals_per_ray"].item() == 256  # coarse net on 64, fine net on 64 + 128
    assert out["evals_per_ray_actual"].item() == 256
    assert ((out["depth"] >= 2) | (out["acc"] < 1e-6)).all() and (out["depth"] <= 4).all()
    coarse_only = Nerf(NerfConfig(**{**SMALL, "fine_samples": 0}))
    assert coarse_only.render(make_rays(3))["evals_per_ray"].item() == 64


def test_empty_rays_cost_nothing_and_render_the_background():
    model = Nerf(NerfConfig(**SMALL))
    rays = make_rays(8)
    rays.far[:4] = rays.near[:4]  # e.g. outside the scene's box
    out = model.render(rays, torch.tensor([0.2, 0.4, 0.6]))
    assert out["rgb"][:4].tolist() == [pytest.approx([0.2, 0.4, 0.6])] * 4
    assert out["evals_per_ray_actual"].item() == 128


def test_training_includes_the_coarse_loss():
    model = Nerf(NerfConfig(**SMALL))
    out = model.render_train(make_rays(6), torch.ones(3), torch.Generator().manual_seed(0))
    assert out["rgb"].shape == out["rgb_coarse"].shape == (6, 3)
    out["rgb_coarse"].sum().backward()
    assert model.coarse.trunk[0].weight.grad.abs().sum() > 0
    assert model.fine.trunk[0].weight.grad is None  # the fine samples are detached


@pytest.fixture
def scene_dir(written):
    return written["root"] / "blender"


def test_nerf_trains_and_renders_through_the_pipeline(scene_dir, tmp_path):
    cfg = load_config(RunConfig, None, [f"data.path={scene_dir}", *TINY, "train.steps=40"])
    assert isinstance(build_field(cfg), Nerf)
    source = scene_source(cfg)
    trainer = Trainer(cfg, tmp_path, source, torch.device("cpu"))
    first = trainer.train_step()
    assert first.loss > 10 ** (-first.psnr / 10)  # fine + coarse MSE > fine MSE alone
    logs = []
    trainer.fit(on_log=logs.append)
    assert trainer.step == 40
    assert logs[-1].loss < first.loss * 0.7
    res = render_split(trainer.model.eval(), cfg, source, "test", tmp_path / "r", trainer.device)
    s = res.stats
    assert s["model"] == "nerf" and s["n_sections"] is None
    assert s["evals_per_ray"] == 16 + 32 and s["evals_per_ray_actual"] == pytest.approx(48)


def test_bad_nerf_config_names_the_key():
    with pytest.raises(UserError, match="nerf.skip"):
        load_config(RunConfig, None, ["model=nerf", "nerf.skip=8"])
    with pytest.raises(UserError, match="key 'model'"):
        load_config(RunConfig, None, ["model=mipnerf"])
