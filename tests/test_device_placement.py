"""Device placement: training, resume, render, eval and every experiment with the model on a
second device (`device_guard`: meta with real numbers), where mixing host and device tensors
fails as on CUDA. Also `pick_device` on CUDA machines (device count monkeypatched)."""

from __future__ import annotations

import json

import pytest
import torch

from autoint_cli import device as devices
from autoint_cli import runs
from autoint_cli.cli import eval as cli_eval
from autoint_cli.cli import experiment as cli_experiment
from autoint_cli.cli.main import main
from autoint_cli.errors import UserError
from autoint_cli.training import checkpoint, trainer

from .device_guard import DEVICE, MixedDevices, OnDevice, on_second_device

TINY = [
    "field.n_sections=4", "field.samples_per_section=2", "field.width=16", "field.layers=3",
    "field.position_bands=3", "field.orientation_bands=1", "field.sampler.width=16",
    "field.sampler.layers=2", "nerf.width=16", "nerf.layers=3", "nerf.skip=0",
    "nerf.samples=8", "nerf.sampler.fine=8", "nerf.position_bands=3",
    "nerf.direction_bands=1", "train.rays_per_step=64", "train.chunk=32", "train.steps=4",
    "train.val_every=2", "train.ckpt_every=2", "train.log_every=2", "render.chunk=512",
]  # fmt: skip


@pytest.fixture
def second_device(monkeypatch):
    """CLI commands pick `DEVICE`; its generators are CPU ones (see `device_guard`)."""
    cpu_generator = lambda device, seed: torch.Generator().manual_seed(seed)  # noqa: E731
    for module in (devices, trainer, checkpoint):
        monkeypatch.setattr(module, "make_generator", cpu_generator)
    for module in (runs, cli_eval, cli_experiment):
        monkeypatch.setattr(module, "pick_device", lambda name="auto": DEVICE)
    with on_second_device():
        yield DEVICE


def test_the_guard_has_real_numbers_and_refuses_mixing(second_device):
    x = torch.arange(6.0).reshape(2, 3).to(second_device)
    assert isinstance(x, OnDevice) and x.device == DEVICE
    assert (x * 2).sum().item() == 30.0 and (x + torch.tensor(1.0)).sum().item() == 21.0
    with pytest.raises(MixedDevices):
        x + torch.ones(3)
    with pytest.raises(RuntimeError, match="numpy"):
        x.numpy()
    assert torch.equal(x.cpu(), torch.arange(6.0).reshape(2, 3))
    # a host checkpoint loads into a model on the device, as on CUDA
    lin = torch.nn.Linear(2, 2).to(second_device)
    lin.load_state_dict({"weight": torch.full((2, 2), 7.0), "bias": torch.ones(2)})
    assert torch.equal(lin.weight.cpu(), torch.full((2, 2), 7.0)) and lin.bias.sum().item() == 2


@pytest.mark.parametrize("model", ["autoint", "nerf"])
def test_train_render_eval_on_a_second_device(written, tmp_path, second_device, model):
    run = tmp_path / "run"
    sets = [f"data.path={written['root'] / 'blender'}", f"model={model}", *TINY]
    sets += ["data.aabb=[[-1.5,-1.5,-1.5],[1.5,1.5,1.5]]"]  # box clipping: render_hits
    assert main(["train", "--run-dir", str(run), *[x for s in sets for x in ("--set", s)]]) == 0
    assert main(["render", str(run), "--split", "test", "--limit", "1"]) == 0
    stats = json.loads((run / "renders" / "test" / "stats.json").read_text())
    assert stats["device"] == "meta" and stats["views"] == 1
    assert main(["eval", str(run), "--lpips", "none", "--out", str(tmp_path / "eval")]) == 0


def test_resume_on_a_second_device(written, tmp_path, second_device):
    run = tmp_path / "run"
    sets = [f"data.path={written['root'] / 'blender'}", *TINY, "train.steps=2"]
    assert main(["train", "--run-dir", str(run), *[x for s in sets for x in ("--set", s)]]) == 0
    assert main(["train", "--run-dir", str(run), "--set", "train.steps=4"]) == 0


EXPERIMENTS = {
    "1d": ["steps=3", "intervals=20"],
    "antiderivative": ["steps=3", "pairs=20"],
    "multivar": ["targets=[gauss2d]", "train.steps=3", "boxes=8", "mc_max_log2=2", "image_size=8"],
    "ct": ["size=16", "angles=16", "subsample=[2]", "activations=[swish]", "steps=3", "rays=32",
           "width=16"],
    "ct-grad": ["size=16", "angles=16", "subsample=[2]", "activations=[swish]", "steps=3",
                "rays=32", "width=16", "supervision=grad", "samples=4"],
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_experiments_on_a_second_device(tmp_path, second_device, name):
    sets = [x for s in EXPERIMENTS[name] for x in ("--set", s)]
    experiment = name.split("-")[0]
    assert main(["experiment", experiment, *sets, "--out", str(tmp_path), "--threads", "1"]) == 0
    assert json.loads((tmp_path / "metrics.json").read_text())["device"] == "meta"


def test_pick_device_indexes_cuda_and_rejects_missing_devices(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    monkeypatch.delenv("LOCAL_RANK", raising=False)
    assert devices.pick_device("auto") == torch.device("cuda", 0)
    assert devices.pick_device("cuda") == torch.device("cuda", 0)
    with pytest.raises(UserError) as e:
        devices.pick_device("cuda:7")
    assert str(e.value) == "device cuda:7: only 1 CUDA device(s) visible"
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 4)
    monkeypatch.setenv("LOCAL_RANK", "3")
    assert devices.pick_device("auto") == torch.device("cuda", 3)
    assert devices.pick_device("cuda") == torch.device("cuda", 3)  # torchrun: its own GPU
    assert devices.pick_device("cuda:1") == torch.device("cuda", 1)  # an explicit index wins
    assert main(["experiment", "1d", "--device", "cuda:9", "--set", "steps=1"]) == 2
    with pytest.raises(UserError, match="not a device name"):
        devices.pick_device("meta")


def test_pick_device_cli_error_is_one_line(monkeypatch, capsys):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert main(["experiment", "1d", "--device", "cuda:7", "--set", "steps=1"]) == 2
    err = capsys.readouterr().err
    assert err == "autoint: error: device cuda:7: only 1 CUDA device(s) visible\n"
