"""GPU presets (bf16, fp16 + loss scaling) and the precision settings behind them."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from autoint_cli.config import load_config, to_dict
from autoint_cli.device import configure_matmul, precision_context
from autoint_cli.training.checkpoint import latest_checkpoint, load_checkpoint
from autoint_cli.training.config import RunConfig
from autoint_cli.training.run import scene_source
from autoint_cli.training.trainer import Trainer

from .test_training import tiny_cfg


@pytest.mark.parametrize("precision", ["bf16", "fp16"])
def test_gpu_presets_are_the_paper_settings_in_one_pass(precision):
    paper = to_dict(load_config(RunConfig, "configs/blender/paper.yaml"))
    preset = to_dict(load_config(RunConfig, f"configs/blender/gpu_{precision}.yaml"))
    assert preset.pop("name") == f"blender_gpu_{precision}"
    assert preset["train"].pop("precision") == precision
    assert preset["train"].pop("chunk") == preset["train"]["rays_per_step"] == 4096
    del paper["name"], paper["train"]["chunk"], paper["train"]["precision"]
    assert preset == paper
    cfg = load_config(RunConfig, f"configs/blender/lego_gpu_{precision}.yaml")  # former name
    assert cfg.train.precision == precision and cfg.render.precision == "fp32"


def test_fp16_trains_with_loss_scaling_and_checkpoints_the_scale(written, tmp_path):
    cfg = tiny_cfg(written["root"] / "blender", "train.precision=fp16", "train.steps=3")
    trainer = Trainer(cfg, tmp_path, scene_source(cfg), torch.device("cpu"))
    assert trainer.scaler.is_enabled()
    trainer.fit()
    assert all(torch.isfinite(p).all() for p in trainer.model.parameters())
    state = load_checkpoint(latest_checkpoint(tmp_path))
    assert state["scaler"]["scale"] == trainer.scaler.get_scale() > 0
    fp32 = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, precision="fp32"))
    assert not Trainer(
        fp32, tmp_path / "b", scene_source(fp32), torch.device("cpu")
    ).scaler.is_enabled()


def test_precision_context_and_tf32_off():
    with precision_context(torch.device("cpu"), "fp32"):
        assert not torch.is_autocast_enabled("cpu")
    with precision_context(torch.device("cpu"), "bf16"):
        assert torch.get_autocast_dtype("cpu") == torch.bfloat16
    saved = torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32
    try:
        torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32 = True
        configure_matmul(torch.device("cuda", 0))  # sets flags only: no GPU needed
        assert not torch.backends.cuda.matmul.allow_tf32 and not torch.backends.cudnn.allow_tf32
    finally:
        torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = saved
