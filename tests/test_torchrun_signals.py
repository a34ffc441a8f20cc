"""`python -m autoint_cli.torchrun` under a storm of SIGTERMs, as a preempted SLURM task gets them
(SLURM signals every process of the job step, the batch script forwards its own copy): one stop
request, the launcher waits for the workers' stop checkpoint, says one line and exits 143."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from autoint_cli.training.checkpoint import latest_checkpoint

TINY = [
    "data.path=builtin", "data.builtin_size=10", "data.builtin_views=4", "field.width=16",
    "field.layers=2", "field.sampler_width=16", "train.rays_per_step=128", "train.chunk=32",
    "train.threads=1", "train.val_every=0", "train.ckpt_every=2", "train.steps=400", "device=cpu",
]  # fmt: skip


def test_repeated_sigterms_to_the_launcher_are_one_quiet_stop(tmp_path):
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "autoint_cli.torchrun", "--standalone", "--nproc_per_node=2"]
    cmd += ["-m", "autoint_cli", "train", "--run-dir", str(run)]
    cmd += [arg for s in TINY for arg in ("--set", s)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    launcher = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while latest_checkpoint(run) is None and launcher.poll() is None:
        assert time.monotonic() < deadline, "no checkpoint within 2 minutes"
        time.sleep(0.02)
    # copies landing while torchrun logs the stop, forwards it and waits for its workers: each
    # used to raise again there (tracebacks, a shutdown cut short, death by SIGTERM: -15)
    for _ in range(100):
        if launcher.poll() is not None:
            break
        os.kill(launcher.pid, signal.SIGTERM)
        time.sleep(0.002)
    _, err = launcher.communicate(timeout=120)
    assert launcher.returncode == 128 + signal.SIGTERM, err
    said = " ".join(err.split())  # rich wraps long lines
    step = int(said.split("SIGTERM: saved checkpoint at step ")[1].split()[0])
    assert said.count("SIGTERM: saved checkpoint at step") == 1, err
    assert latest_checkpoint(run).name == f"step-{step:08d}.pt", err
    assert err.count("autoint: stopped by SIGTERM") == 1, err
    for noise in ("Traceback", "SignalException", "Logging error", "Exception ignored"):
        assert noise not in err, err
