"""What a run folder holds: file modes, the training log (and its resume), and stamps in
config.yaml, the checkpoints, stats.json and the evaluation files."""

import csv
import importlib.util
import json
import os
import stat
import subprocess
from pathlib import Path

import pytest
import torch
import yaml

from autoint_cli import __version__
from autoint_cli.cli.main import main
from autoint_cli.training.checkpoint import list_checkpoints
from autoint_cli.training.logs import COLUMNS, read_log

from .test_training import TINY

REPO = Path(__file__).resolve().parents[1]
STAMP_KEYS = {
    "autoint",
    "git_commit",
    "torch",
    "python",
    "device",
    "device_name",
    "command",
    "seed",
}


def train(run: Path, scene_dir: Path, *extra: str) -> None:
    items = [f"data.path={scene_dir}", *TINY, "device=cpu", "train.seed=7", *extra]
    assert main(["train", "--run-dir", str(run), *[x for i in items for x in ("--set", i)]]) == 0


@pytest.fixture(scope="module")
def run(written, tmp_path_factory):
    """A 6-step run (rows every 2 steps, checkpoints at 3 and 6), rendered and evaluated under
    umask 022."""
    old = os.umask(0o022)
    try:
        run = tmp_path_factory.mktemp("run") / "r"
        steps = ["train.steps=6", "train.log_every=2", "train.ckpt_every=3"]
        if importlib.util.find_spec("tensorboard"):  # events for the TensorBoard test
            steps.append("train.logger=tensorboard")
        train(run, written["root"] / "blender", *steps)
        assert main(["render", str(run), "--split", "test", "--limit", "1"]) == 0
        assert main(["eval", str(run), "--lpips", "none", "--every", "2"]) == 0
    finally:
        os.umask(old)
    return run


def test_run_files_are_0644_under_umask_022(run):
    files = [p for p in run.rglob("*") if p.is_file()]
    names = {p.name for p in files}
    assert {"config.yaml", "log.csv", "loss.png", "rgb_000.png", "depth_000.exr"} <= names
    assert {"stats.json", "metrics.json", "tables.md", "step-00000006.pt"} <= names
    assert {str(p.relative_to(run)): stat.S_IMODE(p.stat().st_mode) for p in files} == {
        str(p.relative_to(run)): 0o644 for p in files
    }
    assert not [p for p in files if p.name.startswith(".tmp-")]


def test_log_csv_has_a_row_per_logged_step(run):
    with open(run / "log.csv", newline="") as f:
        assert tuple(next(csv.reader(f))) == COLUMNS
    rows = read_log(run / "log.csv")
    assert [r["step"] for r in rows] == [2, 4, 6]
    assert all(r["loss"] > 0 and r["rays_per_second"] > 0 and r["lr"] > 0 for r in rows)
    walls = [r["wall_seconds"] for r in rows]
    assert walls == sorted(walls) and walls[0] > 0
    assert (run / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_resume_truncates_rows_beyond_the_checkpoint(written, tmp_path):
    run = tmp_path / "r"
    steps = ["train.steps=6", "train.log_every=1", "train.ckpt_every=3"]
    train(run, written["root"] / "blender", *steps)
    first = read_log(run / "log.csv")
    assert [r["step"] for r in first] == [1, 2, 3, 4, 5, 6]
    list_checkpoints(run)[-1].unlink()  # killed after logging step 6, before its checkpoint
    train(run, written["root"] / "blender", *steps)  # resumes from step 3
    again = read_log(run / "log.csv")
    assert [r["step"] for r in again] == [1, 2, 3, 4, 5, 6]  # no duplicates
    # Resuming is bit-identical on CPU: the re-trained steps log the same losses.
    assert [r["loss"] for r in again] == [r["loss"] for r in first]


def check_stamps(s: dict, device: str | None = "cpu", seed: int | None = 7) -> None:
    assert set(s) == STAMP_KEYS
    assert s["autoint"] == __version__ and s["torch"] == torch.__version__
    assert s["device"] == device and s["seed"] == seed
    assert s["command"].startswith("autoint ")
    if (REPO / ".git").exists():
        head = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True
        ).stdout.strip()
        assert s["git_commit"] == head


def test_stamps_in_config_checkpoint_stats_and_eval(run):
    text = (run / "config.yaml").read_text()
    header = [line[2:] for line in text.splitlines() if line.startswith("# ")]
    stamped = yaml.safe_load("\n".join(header[: len(STAMP_KEYS)]))
    check_stamps(
        {k: (str(v) if k in ("autoint", "torch", "python") else v) for k, v in stamped.items()}
    )
    assert stamped["command"].startswith("autoint train --run-dir")
    ckpt = torch.load(list_checkpoints(run)[-1], weights_only=True)
    check_stamps(ckpt["stamps"])
    check_stamps(json.loads((run / "renders" / "test" / "stats.json").read_text())["stamps"])
    protocol = json.loads((run / "eval" / "metrics.json").read_text())["protocol"]
    check_stamps(protocol["stamps"], seed=None)
    for table in ("tables.md", "tables.tex"):
        assert f"Made by autoint {__version__}" in (run / "eval" / table).read_text()


def test_tensorboard_events_when_installed(run):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run / "tensorboard"))
    events.Reload()
    loss = events.Scalars("train/loss")
    assert [e.step for e in loss] == [2, 4, 6]
    rows = read_log(run / "log.csv")
    assert [e.value for e in loss] == pytest.approx([r["loss"] for r in rows], rel=1e-6)
