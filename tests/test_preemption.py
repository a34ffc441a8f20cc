"""Stop requests (`training.signals`) and the run-folder lock without flock or fcntl.

Repeated SIGTERMs (a scheduler's and a launcher's copies) are one stop request: one checkpoint,
exit 143; a second SIGINT (Ctrl-C twice) exits at once. Where ``flock`` fails (Lustre mounted
``noflock``) or ``fcntl`` is missing (Windows), the lock is an O_EXCL pid file, and the
commands that need no lock run at all."""

from __future__ import annotations

import errno
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from autoint_cli.errors import UserError
from autoint_cli.training import run as run_module
from autoint_cli.training.checkpoint import latest_checkpoint
from autoint_cli.training.run import PID_LOCK_NAME, RunLock
from autoint_cli.training.signals import stop_requests

from .test_distributed import TINY

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}
TRAIN = [sys.executable, "-m", "autoint_cli", "train"]


def sets(*items: str) -> list[str]:
    return [x for item in items for x in ("--set", item)]


def test_repeated_sigterm_is_one_stop_request_and_a_second_sigint_exits_at_once():
    previous = signal.getsignal(signal.SIGTERM)
    try:
        with stop_requests() as stop:
            os.kill(os.getpid(), signal.SIGTERM)
            os.kill(os.getpid(), signal.SIGTERM)  # Slurm's and torchrun's copies
            assert stop == [signal.SIGTERM]
        # stopped on SIGTERM: on the way out, late copies are ignored
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_IGN
        os.kill(os.getpid(), signal.SIGTERM)
        with stop_requests() as stop:
            os.kill(os.getpid(), signal.SIGTERM)
            with pytest.raises(KeyboardInterrupt):  # Ctrl-C after a stop request: at once
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(1)  # the handler runs before this ends
    finally:
        signal.signal(signal.SIGTERM, previous)
    with stop_requests() as stop:
        os.kill(os.getpid(), signal.SIGINT)
        assert stop == [signal.SIGINT]
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)
    assert signal.getsignal(signal.SIGTERM) == previous  # a SIGINT stop restores it


def _train(run: Path, *extra: str) -> subprocess.Popen:
    args = [*TRAIN, "--run-dir", str(run), *sets(*TINY, "train.val_every=0", *extra)]
    return subprocess.Popen(args, stderr=subprocess.PIPE, text=True, env=ENV)


def test_sigterm_twice_saves_one_checkpoint_and_exits_143(tmp_path):
    run = tmp_path / "run"
    proc = _train(run, "train.steps=100000", "train.ckpt_every=2", "train.keep_checkpoints=100")
    deadline = time.monotonic() + 120
    while latest_checkpoint(run) is None:
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    proc.send_signal(signal.SIGTERM)
    time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    err = proc.stderr.read()
    assert proc.wait(60) == 128 + signal.SIGTERM, err
    assert "Traceback" not in err and "autoint: error" not in err, err
    assert err.count("SIGTERM: saved checkpoint at step") == 1, err
    at = int(err.split("SIGTERM: saved checkpoint at step ")[1].split()[0])
    assert torch.load(latest_checkpoint(run), weights_only=True)["step"] == at


def test_flock_unsupported_falls_back_to_an_exclusive_pid_file(tmp_path, monkeypatch):
    class NoFlock:  # Lustre mounted noflock: flock() fails with ENOSYS
        LOCK_EX, LOCK_NB = 2, 4

        @staticmethod
        def flock(fd, op):
            raise OSError(errno.ENOSYS, "Function not implemented")

    monkeypatch.setattr(run_module, "fcntl", NoFlock)
    folder = tmp_path / "run"
    pid_file = folder / PID_LOCK_NAME
    with RunLock(folder):
        assert pid_file.read_text() == f"{os.getpid()} {socket.gethostname()}\n"
        with pytest.raises(UserError) as held:
            RunLock(folder).__enter__()
        message = str(held.value)
        assert message.startswith(f"{folder}: in use by autoint train (pid {os.getpid()} on ")
        assert str(pid_file) in message and "\n" not in message
    assert not pid_file.exists()  # removed on exit
    # left by a process of this host that is gone (kill -9): taken over
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()  # fmt: skip
    pid_file.write_text(f"{dead} {socket.gethostname()}\n")
    with RunLock(folder):
        assert pid_file.read_text().split()[0] == str(os.getpid())
    # another machine's: can't be checked, so it is named for the user to delete
    pid_file.write_text("4242 other-node\n")
    with pytest.raises(UserError, match=r"pid 4242 on other-node; .* delete .*\.lock-pid"):
        RunLock(folder).__enter__()
    # any other flock failure: one line naming the folder
    monkeypatch.setattr(
        NoFlock,
        "flock",
        staticmethod(lambda fd, op: (_ for _ in ()).throw(OSError(errno.EIO, "I/O error"))),
    )
    pid_file.unlink()
    with pytest.raises(UserError, match=rf"^{folder}: cannot lock it \(I/O error\)$"):
        RunLock(folder).__enter__()


def test_commands_work_without_fcntl(tmp_path):
    """As on Windows: `import fcntl` fails; help, configs, eval and even train still work."""
    (tmp_path / "site").mkdir()
    (tmp_path / "site" / "sitecustomize.py").write_text("import sys\nsys.modules['fcntl'] = None\n")
    env = {**ENV, "PYTHONPATH": os.pathsep.join([str(tmp_path / "site"), *sys.path])}
    cli = [sys.executable, "-m", "autoint_cli"]

    def autoint(*args):
        return subprocess.run([*cli, *args], capture_output=True, text=True, env=env)

    blocked = subprocess.run([sys.executable, "-c", "import fcntl"], capture_output=True, env=env)
    assert blocked.returncode != 0  # the test does block it
    assert autoint("--help").returncode == 0
    assert autoint("configs").returncode == 0
    assert autoint("scene-info", "--help").returncode == 0
    missing = autoint("eval", str(tmp_path / "nothing"))
    assert missing.returncode == 2 and "not a run folder" in missing.stderr, missing.stderr
    run = tmp_path / "run"
    trained = autoint("train", "--run-dir", str(run), *sets(*TINY, "train.steps=2"))
    assert trained.returncode == 0, trained.stderr
    assert not (run / PID_LOCK_NAME).exists()
