"""Training runs end to end on a tiny built-in scene: smoke, determinism, resume after kill -9,
config errors and the render command."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from autoint_cli.cli.main import main
from autoint_cli.config import load_config
from autoint_cli.training.checkpoint import latest_checkpoint, load_checkpoint
from autoint_cli.training.config import RunConfig
from autoint_cli.training.run import scene_source
from autoint_cli.training.trainer import Trainer

TINY = [
    "field.n_sections=4",
    "field.samples_per_section=2",
    "field.width=16",
    "field.layers=3",
    "field.position_bands=3",
    "field.orientation_bands=1",
    "field.sampler.width=16",
    "field.sampler.layers=2",
    "train.rays_per_step=64",
    "train.chunk=32",
    "train.lr=5e-3",
    "train.val_every=0",
    "render.chunk=512",
]


def tiny_cfg(scene_dir, *extra):
    return load_config(RunConfig, None, [f"data.path={scene_dir}", *TINY, *extra])


@pytest.fixture
def scene_dir(written):
    return written["root"] / "blender"


def weights(run_dir):
    return load_checkpoint(latest_checkpoint(run_dir))["model"]


def test_training_reduces_the_loss(scene_dir, tmp_path):
    cfg = tiny_cfg(scene_dir, "train.steps=60")
    trainer = Trainer(cfg, tmp_path, scene_source(cfg), torch.device("cpu"))
    first = trainer.train_step().loss
    logs = []
    trainer.fit(on_log=logs.append)
    assert trainer.step == 60
    assert sum(x.loss for x in logs[-2:]) / 2 < first * 0.7
    record = trainer.validate()
    assert record["val_psnr"] > 10


def test_training_is_deterministic_and_resume_is_exact(scene_dir, tmp_path):
    decay = "train.lr_decay_steps=12"  # the same schedule for the 12- and the 6-step run
    cfg = tiny_cfg(scene_dir, "train.steps=12", "train.ckpt_every=6", decay)
    Trainer(cfg, tmp_path / "a", scene_source(cfg), torch.device("cpu")).fit()
    Trainer(cfg, tmp_path / "b", scene_source(cfg), torch.device("cpu")).fit()
    half = tiny_cfg(scene_dir, "train.steps=6", "train.ckpt_every=6", decay)
    Trainer(half, tmp_path / "c", scene_source(half), torch.device("cpu")).fit()
    resumed = Trainer(cfg, tmp_path / "c", scene_source(cfg), torch.device("cpu"))
    assert resumed.step == 6
    resumed.fit()
    a, b, c = weights(tmp_path / "a"), weights(tmp_path / "b"), weights(tmp_path / "c")
    for k in a:
        assert torch.equal(a[k], b[k]), k  # same seed → same weights
        assert torch.equal(a[k], c[k]), k  # 6 + 6 resumed steps == 12 straight steps


def test_kill_9_then_resume_finishes(scene_dir, tmp_path):
    run = tmp_path / "run"
    args = [
        sys.executable,
        "-m",
        "autoint_cli.cli.main",
        "train",
        "--run-dir",
        str(run),
        "--set",
        f"data.path={scene_dir}",
        "--set",
        "train.steps=400",
        "--set",
        "train.ckpt_every=5",
        "--set",
        "device=cpu",
    ]
    for item in TINY:
        args += ["--set", item]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    deadline = time.time() + 120
    while time.time() < deadline and latest_checkpoint(run) is None:
        time.sleep(0.2)
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    killed_at = load_checkpoint(latest_checkpoint(run))["step"]
    assert 0 < killed_at < 400
    done = subprocess.run(args, capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "resuming" in done.stderr
    assert load_checkpoint(latest_checkpoint(run))["step"] == 400


def test_bad_config_is_a_one_line_error(tmp_path, capsys):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("train:\n  stpes: 10\n")
    assert main(["train", str(cfg), "--run-dir", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.yaml" in err and "train.stpes" in err
    assert main(["train", "--set", "field.n_sections=0", "--run-dir", str(tmp_path / "r")]) == 2
    assert "field.n_sections" in capsys.readouterr().err
    assert (
        main(["train", "--set", "data.path=/nonexistent", "--run-dir", str(tmp_path / "r2")]) == 2
    )
    assert "/nonexistent" in capsys.readouterr().err


def test_render_writes_images_depth_video_and_timings(scene_dir, tmp_path, capsys):
    run = tmp_path / "run"
    overrides = [
        x for item in [f"data.path={scene_dir}", *TINY, "train.steps=3"] for x in ("--set", item)
    ]
    assert main(["train", "--run-dir", str(run), *overrides]) == 0
    assert main(["render", str(run), "--split", "test", "--limit", "2"]) == 0
    out = run / "renders" / "test"
    assert {p.name for p in out.iterdir()} >= {
        "rgb_000.png",
        "rgb_001.png",
        "depth_000.exr",
        "depth_000.png",
        "stats.json",
    }
    stats = json.loads((out / "stats.json").read_text())
    assert stats["views"] == 2 and stats["evals_per_ray"] == 2 * 5 + 1
    assert stats["ms_per_frame_mean"] > 0
    assert main(["render", str(run), "--split", "path", "--every", "10"]) == 0
    assert (run / "renders" / "path" / "video.mp4").stat().st_size > 0
    assert main(["render", str(run), "--sections", "8", "--limit", "1"]) == 0
    stats8 = json.loads((run / "renders" / "test-N8" / "stats.json").read_text())
    assert stats8["evals_per_ray"] == 2 * 9 and not stats8["sampler"]
    assert main(["render", str(tmp_path / "nope")]) == 2
    assert "not a run folder" in capsys.readouterr().err
