"""field.sampler.lr_scale: the sampling network's own learning rate (an Adam parameter group)."""

import pytest
import torch

from autoint_cli.config import ConfigValueError
from autoint_cli.render.field import FieldConfig, RadianceField
from autoint_cli.render.samplers.network import PaperConfig
from autoint_cli.render.samplers.uniform import UniformConfig
from autoint_cli.training.run import scene_source
from autoint_cli.training.trainer import Trainer

from .test_training import tiny_cfg


def test_sampler_lr_scale_sets_the_sampler_step_size(written, tmp_path):
    cfg = tiny_cfg(written["root"] / "blender", "field.sampler.lr_scale=10")
    trainer = Trainer(cfg, tmp_path, scene_source(cfg), torch.device("cpu"))
    lr = cfg.train.lr
    assert [g["lr"] for g in trainer.opt.param_groups] == [lr, 10 * lr]
    model = trainer.model
    before = {n: p.detach().clone() for n, p in model.named_parameters()}
    trainer.train_step()
    moved = {n: (p.detach() - before[n]).abs().max().item() for n, p in model.named_parameters()}
    # Adam's first step moves every parameter with a gradient by its lr (|g| ≫ eps); the
    # sampler's last layer starts at zero, so it is the only sampler layer with a gradient yet.
    assert moved["sampler.mlp.2.weight"] == pytest.approx(10 * lr, rel=1e-3)
    field = max(v for n, v in moved.items() if not n.startswith("sampler"))
    assert field == pytest.approx(lr, rel=1e-3)
    trainer.train_step()  # the schedule scales both groups alike
    lrs = [g["lr"] for g in trainer.opt.param_groups]
    assert lrs[1] == pytest.approx(10 * lrs[0]) and lrs[0] < lr


def test_scale_one_keeps_a_single_group_and_bad_scales_are_rejected():
    field = RadianceField(
        FieldConfig(n_sections=4, width=8, layers=2, sampler=PaperConfig(width=8))
    )
    groups = field.param_groups(1e-3)
    assert len(groups) == 1 and len(groups[0]["params"]) == len(list(field.parameters()))
    uniform = RadianceField(FieldConfig(n_sections=4, width=8, layers=2, sampler=UniformConfig()))
    assert len(uniform.param_groups(1e-3)) == 1
    with pytest.raises(ConfigValueError):
        PaperConfig(lr_scale=0.0).validate()
