"""train.max_minutes: training stops cleanly on a wall-clock or CPU-time budget (checkpoint
saved) and the budget counts over resumes."""

import torch

from autoint_cli.training.checkpoint import latest_checkpoint, load_checkpoint
from autoint_cli.training.run import scene_source
from autoint_cli.training.trainer import Trainer

from .test_training import tiny_cfg

BUDGET = ["train.rays_per_step=32", "train.steps=1000000"]


def test_max_minutes_stops_saves_and_counts_over_resumes(written, tmp_path):
    root = written["root"] / "blender"
    cfg = tiny_cfg(root, *BUDGET, "train.max_minutes=0.01")
    source = scene_source(cfg)
    trainer = Trainer(cfg, tmp_path, source, torch.device("cpu"))
    trainer.fit()
    assert 0 < trainer.step < cfg.train.steps and trainer.out_of_time()
    assert 0.6 <= trainer.train_seconds < 5.0
    state = load_checkpoint(latest_checkpoint(tmp_path))
    assert state["step"] == trainer.step and state["train_seconds"] == trainer.train_seconds
    assert state["history"][-1] == {"step": trainer.step, "stopped": "max_minutes"}
    again = Trainer(cfg, tmp_path, source, torch.device("cpu"))  # resume: the budget is spent
    again.fit()
    assert again.step == trainer.step
    more = tiny_cfg(root, *BUDGET, "train.max_minutes=0.02")
    longer = Trainer(more, tmp_path, source, torch.device("cpu"))
    longer.fit()
    assert longer.step > trainer.step and longer.train_seconds >= 1.2


def test_cpu_clock_counts_process_time(written, tmp_path):
    cfg = tiny_cfg(
        written["root"] / "blender", *BUDGET, "train.max_minutes=0.01", "train.clock=cpu"
    )
    trainer = Trainer(cfg, tmp_path, scene_source(cfg), torch.device("cpu"))
    trainer.fit()
    assert trainer.out_of_time() and trainer.spent_seconds == trainer.cpu_seconds >= 0.6
    assert trainer.cpu_seconds < 0.6 + 5.0  # stopped at the first step past the budget
    state = load_checkpoint(latest_checkpoint(tmp_path))
    assert state["train_cpu_seconds"] == trainer.cpu_seconds
