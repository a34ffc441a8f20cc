"""The model contract and the runs layer: a third model registered in a few lines trains,
renders and evaluates through the CLI; render folders and float metrics agree between
`autoint render` and `autoint eval`; models refuse options they cannot honour."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from torch import nn

from autoint_cli.cli.main import main
from autoint_cli.evaluation import read_metrics_json
from autoint_cli.metrics import psnr
from autoint_cli.rays import Rays
from autoint_cli.render.field import FieldConfig, FieldRenderOptions, RadianceField
from autoint_cli.render.model import Model, RenderOutput, TrainOutput
from autoint_cli.render.nerf import Nerf, NerfConfig
from autoint_cli.render.registry import ModelSpec, registered
from autoint_cli.render.samplers.coarse_fine import CoarseFineConfig
from autoint_cli.render.samplers.network import PaperConfig
from autoint_cli.render.samplers.uniform import UniformConfig
from autoint_cli.runs import open_run

from .test_training import TINY


class Constant(nn.Module):
    """A third model: one learned colour for every ray."""

    def __init__(self, _section=None):
        super().__init__()
        self.logit = nn.Parameter(torch.zeros(3))

    def render_train(self, rays, background, generator=None) -> TrainOutput:
        n = len(rays)
        rgb = torch.sigmoid(self.logit).expand(n, 3)
        return TrainOutput({"rgb": rgb}, rays.near.new_ones(n), rays.near.clone())

    forward = render_train

    def render(self, rays, background=None, options=None) -> RenderOutput:
        out = self.render_train(rays, background)
        return RenderOutput(out.rgb, out.depth, out.acc, 0, torch.tensor(0.0))


@pytest.fixture
def constant_model():
    with registered(ModelSpec("constant", "Constant", None, Constant)):
        yield


def cli_overrides(written, *extra):
    items = [f"data.path={written['root'] / 'blender'}", *TINY, *extra]
    return [x for item in items for x in ("--set", item)]


def test_a_registered_third_model_trains_renders_and_evaluates(constant_model, written, tmp_path):
    run = tmp_path / "constant"
    extra = ["model=constant", "train.steps=100", "train.lr=0.05", "train.lr_decay_gamma=1"]
    assert main(["train", "--run-dir", str(run), *cli_overrides(written, *extra)]) == 0
    assert main(["render", str(run), "--save-float"]) == 0
    assert main(["eval", str(run), "--lpips", "none"]) == 0
    r = open_run(run)
    assert isinstance(r.model, Model) and r.sections is None and r.method == "Constant"
    learned = torch.sigmoid(r.model.logit).detach().numpy()
    # MSE to a constant is least at the mean training colour: the model learned it
    images = r.source.scene.images[r.source.scene.splits["train"]][..., :3]
    np.testing.assert_allclose(learned, images.reshape(-1, 3).mean(0), atol=0.03)
    rgb = np.load(run / "renders" / "test" / "rgb_000.npy", allow_pickle=False)
    np.testing.assert_allclose(rgb, np.broadcast_to(learned, rgb.shape), atol=1e-6)
    views, scenes, _ = read_metrics_json(run / "eval" / "metrics.json")
    gt = r.source.view("test", 0)[1].numpy()
    assert scenes[0].method == "Constant" and scenes[0].sections is None
    assert views[0].psnr == pytest.approx(psnr(rgb, gt), abs=1e-9)


@pytest.fixture(scope="module")
def trained(written, tmp_path_factory):
    run = tmp_path_factory.mktemp("contract") / "run"
    assert main(["train", "--run-dir", str(run), *cli_overrides(written, "train.steps=5")]) == 0
    return run


def test_eval_after_render_equals_eval_without_reuse(trained, tmp_path):
    # `render --sections <trained N>` writes the folder eval reads, with the checkpoint's step
    assert main(["render", str(trained), "--sections", "4", "--save-float"]) == 0
    folder = trained / "renders" / "test"
    stats = json.loads((folder / "stats.json").read_text())
    assert stats["step"] == 5 and stats["n_sections"] == 4 and stats["sampler"]
    assert not (trained / "renders" / "test-N4").exists()
    written_at = (folder / "stats.json").stat().st_mtime_ns
    reused, fresh = tmp_path / "reused", tmp_path / "fresh"
    assert main(["eval", str(trained), "--lpips", "none", "--out", str(reused)]) == 0
    assert (folder / "stats.json").stat().st_mtime_ns == written_at  # reused, not rendered
    assert main(["eval", str(trained), "--lpips", "none", "--no-reuse", "--out", str(fresh)]) == 0
    a, b = (
        read_metrics_json(reused / "metrics.json")[0],
        read_metrics_json(fresh / "metrics.json")[0],
    )
    assert [v.view for v in a] == [v.view for v in b] == ["r_0", "r_1"]
    for x, y in zip(a, b, strict=True):
        assert abs(x.psnr - y.psnr) < 1e-6 and abs(x.ssim - y.ssim) < 1e-9


def test_render_folders_are_named_in_one_place(trained):
    r = open_run(trained)
    assert r.render_folder("test") == r.render_folder("test", 4) == trained / "renders" / "test"
    assert r.render_folder("test", 8) == trained / "renders" / "test-N8"
    assert r.render_folder("val", 4, sampler=False) == trained / "renders" / "val-N4-uniform"
    assert r.settings() == [(4, True)]
    assert r.settings([2, 4], speed=True) == [(4, True), (2, False), (4, False)]


def rays(n=16):
    g = torch.Generator().manual_seed(0)
    d = torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=-1)
    near, far = torch.full((n,), 2.0), torch.full((n,), 6.0)
    return Rays(-4 * d, d, near, far, torch.zeros(n, 6))


def test_the_sampler_is_turned_off_by_the_options_not_by_editing_the_model():
    torch.manual_seed(0)
    cfg = FieldConfig(n_sections=4, width=16, layers=2, sampler=PaperConfig(width=16, layers=2))
    field = RadianceField(cfg).eval()
    with torch.no_grad():  # a sampler that moves the posts (a fresh one keeps them uniform)
        for p in field.sampler.parameters():
            p.add_(torch.randn_like(p))
    plain = RadianceField(FieldConfig(**{**cfg.__dict__, "sampler": UniformConfig()})).eval()
    plain.load_state_dict(field.state_dict(), strict=False)  # the same nets, no sampler
    with torch.no_grad():
        on = field.render(rays(), 1.0)
        off = field.render(rays(), 1.0, FieldRenderOptions(use_sampler=False))
        uniform = plain.render(rays(), 1.0)
    assert on.settings["sampler"] and not off.settings["sampler"]
    assert (on.evals_per_ray, off.evals_per_ray) == (2 * 5 + 1, 2 * 5)
    torch.testing.assert_close(off.rgb, uniform.rgb, rtol=0, atol=0)
    assert (on.rgb - off.rgb).abs().max() > 1e-6


def test_models_refuse_options_they_cannot_honour_and_forward_is_the_training_render():
    model = Nerf(NerfConfig(width=8, layers=2, skip=0, samples=4, sampler=CoarseFineConfig(fine=4)))
    with pytest.raises(ValueError, match="n_sections"):
        model.render(rays(), 1.0, FieldRenderOptions(n_sections=8))
    with pytest.raises(ValueError, match="early_stop"):
        model.render(rays(), 1.0, FieldRenderOptions(early_stop=1e-4))
    g = [torch.Generator().manual_seed(1) for _ in range(2)]
    train, fwd = model.render_train(rays(), 1.0, g[0]), model(rays(), 1.0, g[1])
    assert list(train.colors) == ["rgb", "rgb_coarse"] and train.losses == {}
    torch.testing.assert_close(train.rgb, fwd.rgb, rtol=0, atol=0)
