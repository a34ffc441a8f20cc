"""train.max_minutes: training stops cleanly on a wall-clock or CPU-time budget (checkpoint
saved), the budget counts over resumes, and the progress display shows the budget's minutes."""

import io
import re

import torch
from rich.console import Console

from autoint_cli import progress
from autoint_cli.cli.main import main
from autoint_cli.progress import Progress
from autoint_cli.training.checkpoint import latest_checkpoint, load_checkpoint
from autoint_cli.training.run import scene_source
from autoint_cli.training.trainer import Trainer

from .test_training import TINY, tiny_cfg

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


def test_a_time_budget_shows_minutes_spent_of_it_with_the_time_left(monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(progress.time, "perf_counter", lambda: clock[0])
    buf = io.StringIO()
    console = Console(file=buf, width=200, force_terminal=False)
    bar = Progress("train", 600.0, "min", console, start=120.0)  # 2 of 10 minutes spent
    clock[0] += 60.0  # a minute later, one more minute of the budget spent
    bar.update(180.0, "step 438  loss 0.0123", line=True)
    bar.close(final=False)
    # the budget is spent at 1 s/s: 7 minutes left
    assert (
        buf.getvalue().strip()
        == "train: 3.0/10.0 min (30 %), ETA 7 min 00 s — step 438  loss 0.0123"
    )


def test_time_budgeted_training_shows_the_budget_not_the_step_bound(written, tmp_path, capsys):
    items = [f"data.path={written['root'] / 'blender'}", *TINY, *BUDGET]
    items += ["train.max_minutes=0.02", "train.log_every=1"]
    args = ["train", "--run-dir", str(tmp_path / "run"), *[x for i in items for x in ("--set", i)]]
    assert main(args) == 0
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("train: ")]
    assert len(lines) >= 2, lines
    for line in lines:
        spent, budget = re.match(r"train: (\d+\.\d\d)/(\d+\.\d\d) min \(\d+ %\)", line).groups()
        assert budget == "0.02" and float(spent) <= 0.02 and "1000000" not in line
    assert "ETA" in lines[0] and re.search(r"— step \d+  loss", lines[0])
