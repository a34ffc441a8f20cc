"""A sampler is one module (this one) and one registration line, and every model takes it.

`Geometric` places the posts of each ray at near + (far − near)·(i/N)^power (denser near the
camera), jittered in training, and keeps a step count as state (a buffer, so it travels in the
checkpoint, advanced by the after-step hook). Registered for the test only, it trains, resumes,
renders and evaluates with AutoInt and with NeRF through the CLI, shows its settings in
``autoint train --help`` and is a method of ``autoint reproduce samplers``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
import torch
import yaml

from autoint_cli.cli.main import main
from autoint_cli.config import ConfigValueError
from autoint_cli.evaluation import read_metrics_json
from autoint_cli.render.samplers import RaySamples, Sampler, SamplerConfig, SamplerSpec, registered
from autoint_cli.training.checkpoint import load_latest
from autoint_cli.training.logs import read_log

from .conftest import SIZE
from .test_render_nerf import TINY as NERF_TINY
from .test_training import TINY


@dataclass
class GeometricConfig(SamplerConfig):
    kind: str = "geometric"
    power: float = 1.5  # posts at near + (far − near)·(i/N)^power

    def validate(self) -> None:
        if self.power <= 0:
            raise ConfigValueError("power", "must be > 0")


class Geometric(Sampler):
    """Posts denser near the camera; training moves each level by up to half a step."""

    def __init__(self, settings: GeometricConfig, n: int):
        super().__init__(settings, n)
        self.register_buffer("steps", torch.zeros((), dtype=torch.int64))

    def sample(self, rays, n=None, probe=None, generator=None, train=False) -> RaySamples:
        n = n or self.n
        u = torch.linspace(0.0, 1.0, n + 1, dtype=rays.near.dtype, device=rays.near.device)
        u = u.expand(len(rays), n + 1)
        if train:
            dev = generator.device if generator is not None else u.device
            xi = torch.rand((len(rays), n - 1), generator=generator, device=dev) - 0.5
            u = torch.cat([u[:, :1], u[:, 1:-1] + xi.to(u) / n, u[:, -1:]], -1)
        t = rays.near[:, None] + (rays.far - rays.near)[:, None] * u**self.settings.power
        return RaySamples(t)

    def after_step(self, all_max=None) -> None:
        self.steps += 1


GEOMETRIC = SamplerSpec("geometric", GeometricConfig, Geometric, "posts denser near the camera")


@pytest.fixture
def geometric():
    with registered(GEOMETRIC):  # the one registration line
        yield


def sets(*items):
    return [x for item in items for x in ("--set", item)]


MODELS = {  # model → (its section, overrides of a tiny run)
    "autoint": ("field", TINY),
    "nerf": ("nerf", NERF_TINY),
}


@pytest.mark.parametrize("model", sorted(MODELS))
def test_a_plugin_sampler_trains_resumes_renders_evaluates(geometric, model, written, tmp_path):
    section, tiny = MODELS[model]
    run = tmp_path / model
    base = [f"data.path={written['root'] / 'blender'}", *tiny, f"{section}.sampler.kind=geometric"]
    base += [f"{section}.sampler.power=2", "train.log_every=1"]
    assert main(["train", "--run-dir", str(run), *sets(*base, "train.steps=6")]) == 0
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved[section]["sampler"] == {"kind": "geometric", "power": 2.0}
    _, state, _ = load_latest(run)
    assert int(state["model"]["sampler.steps"]) == 6  # the sampler's state is checkpointed

    # resume: the sampler's state comes back and keeps counting
    assert main(["train", "--run-dir", str(run), *sets("train.steps=9")]) == 0
    assert [r["step"] for r in read_log(run / "log.csv")] == list(range(1, 10))
    _, state, _ = load_latest(run)
    assert int(state["model"]["sampler.steps"]) == 9
    # its settings decide what the weights mean: another power is refused
    assert main(["train", "--run-dir", str(run), *sets(f"{section}.sampler.power=3")]) == 2

    assert main(["render", str(run), "--split", "test", "--limit", "1", "--save-float"]) == 0
    rgb = np.load(run / "renders" / "test" / "rgb_000.npy", allow_pickle=False)
    assert rgb.shape == (SIZE, SIZE, 3) and rgb.min() >= 0.0 and rgb.max() <= 1.0
    out = tmp_path / f"{model}_eval"
    assert main(["eval", str(run), "--lpips", "none", "--out", str(out)]) == 0
    views, scenes, _ = read_metrics_json(out / "metrics.json")
    assert len(views) == 2 and math.isfinite(scenes[0].psnr) and scenes[0].psnr > 5


def test_the_sampler_places_what_the_models_render(geometric):
    """AutoInt's posts and NeRF's points are the sampler's distances, N + 1 of them."""
    from autoint_cli.rays import Rays
    from autoint_cli.render.field import FieldConfig, RadianceField
    from autoint_cli.render.nerf import Nerf, NerfConfig

    n = 4
    rays = Rays(torch.zeros(2, 3), torch.tensor([[0.0, 0, 1]] * 2), torch.tensor([1.0, 2.0]),
                torch.tensor([5.0, 4.0]), torch.zeros(2, 6))  # fmt: skip
    u = torch.linspace(0, 1, n + 1) ** 1.5
    want = rays.near[:, None] + (rays.far - rays.near)[:, None] * u
    field = RadianceField(FieldConfig(n_sections=n, width=8, layers=2, sampler=GeometricConfig()))
    torch.testing.assert_close(field.posts(rays), want)
    nerf = Nerf(NerfConfig(width=8, layers=3, skip=0, samples=n + 1, sampler=GeometricConfig()))
    assert nerf.fine is None and nerf.nominal_evals == n + 1  # no probe: one network
    from autoint_cli.render.model import RenderOptions

    out = nerf.render(rays, torch.ones(3), RenderOptions(keep_samples=True))
    torch.testing.assert_close(out.samples, want)


def test_a_plugin_sampler_is_documented_and_a_reproduce_method(geometric, capsys, tmp_path):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = capsys.readouterr().out
    assert "sampler.power (float, default 1.5): posts at near + (far − near)·(i/N)^power" in text
    assert "posts denser near the camera (<model section>.sampler.kind: geometric)" in text
    argv = ["reproduce", "samplers", "--dry-run", "--settings", "builtin", "--sections", "8",
            "--samplers", "uniform", "geometric", "--seeds", "0",
            "--out", str(tmp_path)]  # fmt: skip
    assert main(argv) == 0
    uniform, geometric_run = capsys.readouterr().out.strip().splitlines()
    assert "field.sampler.kind=geometric" in geometric_run and "N8_geometric_s0" in geometric_run


def test_registration_is_scoped(written, tmp_path, capsys):
    from autoint_cli.render.samplers import sampler_names

    with registered(GEOMETRIC):
        assert "geometric" in sampler_names()
    assert "geometric" not in sampler_names()
    argv = ["train", "--run-dir", str(tmp_path / "x"), *sets("field.sampler.kind=geometric")]
    assert main(argv) == 2
    assert "key 'field.sampler.kind': must be one of uniform, paper" in capsys.readouterr().err
