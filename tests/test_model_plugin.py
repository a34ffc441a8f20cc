"""A model brings its own config section: one module (this one) and one registration line.

`Dummy` is a density + colour MLP sampled at K fixed points per ray, with its own settings
dataclass; registered for the test only, it trains, resumes, renders, evaluates and appears in
`autoint reproduce` through the CLI, its section (``dummy:``) the only model section of its runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import torch
import yaml
from torch import Tensor, nn

from autoint_cli.cli.main import main
from autoint_cli.config import ConfigValueError
from autoint_cli.render.aabb import render_hits
from autoint_cli.render.compositing import composite, weights_from_optical_depth
from autoint_cli.render.model import RenderOutput, TrainOutput, train_output
from autoint_cli.render.registry import ModelSpec, registered
from autoint_cli.render.sampling import uniform_posts
from autoint_cli.training.logs import read_log

from .conftest import SIZE
from .test_training import TINY


@dataclass
class DummyConfig:
    width: int = 8  # hidden width of the MLP
    samples: int = 4  # K: fixed points per ray, evenly spaced from near to far

    def validate(self) -> None:
        if self.samples < 2:
            raise ConfigValueError("samples", "must be ≥ 2")


class Dummy(nn.Module):
    """σ and colour of a point x [.., 3] from one hidden-layer MLP; quadrature at K points."""

    def __init__(self, cfg: DummyConfig):
        super().__init__()
        self.cfg = cfg
        self.mlp = nn.Sequential(nn.Linear(3, cfg.width), nn.ReLU(), nn.Linear(cfg.width, 4))

    def _render(self, rays, background) -> dict[str, Tensor]:
        t = uniform_posts(rays.near, rays.far, self.cfg.samples - 1)  # [n, K]
        x = rays.origins.unsqueeze(1) + t.unsqueeze(-1) * rays.directions.unsqueeze(1)
        raw = self.mlp(x)  # [n, K, 4]
        delta = ((rays.far - rays.near) / self.cfg.samples).unsqueeze(-1)  # [n, 1]
        w, t_end = weights_from_optical_depth(nn.functional.softplus(raw[..., 0]) * delta)
        return composite(w, torch.sigmoid(raw[..., 1:]), t_end, background, t)

    def render_train(self, rays, background, generator=None) -> TrainOutput:
        return train_output(render_hits(self._render, rays, background))

    forward = render_train

    def render(self, rays, background=None, options=None) -> RenderOutput:
        out = render_hits(self._render, rays, background)
        k = self.cfg.samples
        return RenderOutput(out["rgb"], out["depth"], out["acc"], k, torch.tensor(float(k)))


DUMMY = ModelSpec("dummy", "Dummy", DummyConfig, Dummy, summary=lambda c, n: f"Dummy K={c.samples}")


@pytest.fixture
def dummy():
    with registered(DUMMY):  # the one registration line
        yield


def sets(*items):
    return [x for item in items for x in ("--set", item)]


def test_a_plugin_model_with_its_own_section_trains_resumes_renders_evaluates(
    dummy, written, tmp_path, capsys
):
    run = tmp_path / "dummy"
    extra = [
        "model=dummy",
        "dummy.width=16",
        "dummy.samples=6",
        "train.lr=3e-2",
        "train.rays_per_step=1024",
        "train.chunk=1024",
        "train.val_every=0",
    ]
    # TINY also sets field.* and nerf.*: other models' sections, ignored for a dummy run
    base = [f"data.path={written['root'] / 'blender'}", *TINY, *extra]
    assert (
        main(["train", "--run-dir", str(run), *sets(*base, "train.steps=150", "train.log_every=1")])
        == 0
    )
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved["dummy"] == {"width": 16, "samples": 6}
    assert not {"field", "nerf"} & saved.keys()  # only the chosen model's section
    log = read_log(run / "log.csv")
    assert [r["step"] for r in log] == list(range(1, 151))
    losses = [r["loss"] for r in log]
    assert np.mean(losses[-10:]) < 0.6 * np.mean(losses[:10])  # it learns

    # resume to 60 steps: continues from the saved step 40, not from 0
    assert main(["train", "--run-dir", str(run), *sets("train.steps=160")]) == 0
    log = read_log(run / "log.csv")
    assert [r["step"] for r in log] == list(range(1, 161))
    # changing the model's own settings would change what the weights mean: refused
    capsys.readouterr()
    assert main(["train", "--run-dir", str(run), *sets("dummy.width=32", "train.steps=170")]) == 2
    assert "dummy.width" in capsys.readouterr().err

    assert main(["render", str(run), "--save-float"]) == 0
    rgb = np.load(run / "renders" / "test" / "rgb_000.npy", allow_pickle=False)
    assert rgb.shape == (SIZE, SIZE, 3)
    assert rgb.min() >= 0.0 and rgb.max() <= 1.0 and rgb.std() > 0  # a picture, not a constant

    assert main(["eval", str(run), "--lpips", "none"]) == 0
    table = (run / "eval" / "tables.md").read_text()
    assert "Dummy" in table


def test_a_plugin_model_is_a_reproduce_method_and_documented(dummy, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = ["--scenes", "builtin", "--parts", "table2", "--dry-run"]
    assert main(["reproduce", *args, "--methods", "dummy,nerf"]) == 0
    out = capsys.readouterr().out
    assert "runs/reproduce-paper/blender/builtin/dummy" in out
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    assert "dummy.samples (int, default 4): K: fixed points per ray" in capsys.readouterr().out


def test_registration_is_scoped(tmp_path):
    from autoint_cli.render.registry import model_names

    with registered(DUMMY):
        assert "dummy" in model_names()
    assert "dummy" not in model_names()
    assert main(["train", "--run-dir", str(tmp_path / "x"), *sets("model=dummy")]) == 2
