"""Reproducibility stamps: what produced a file — package version, git commit, torch, device,
command line, seed — as one plain dict (str/int/None only, so checkpoints stay loadable with
``torch.load(weights_only=True)``), recorded in config.yaml's header, every checkpoint,
``stats.json`` and every evaluation file.

Example::

    >>> s = stamps(seed=3)
    >>> sorted(s)
    ['autoint', 'command', 'device', 'device_name', 'git_commit', 'python', 'seed', 'torch']
    >>> s["seed"], s["autoint"] == __version__
    (3, True)
"""

from __future__ import annotations

import functools
import platform
import shlex
import subprocess
import sys
from pathlib import Path

from . import __version__

#: The command line being run (``autoint <args>``); the CLI sets it, else ``sys.argv``.
_command: list[str] | None = None


def set_command(argv: list[str]) -> None:
    """Record the command line that `stamps` reports (called by ``autoint``'s ``main``)."""
    global _command
    _command = list(argv)


@functools.cache
def git_commit() -> str | None:
    """``git rev-parse HEAD`` of the checkout this package runs from (2 s timeout); None when
    it is not in a git checkout (e.g. installed from a wheel) or git is missing."""
    here = Path(__file__).resolve().parent
    try:
        top = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "--show-toplevel", "HEAD"],
            capture_output=True,
            text=True,
            timeout=2,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    lines = top.stdout.split()
    # Only our own checkout counts: a wheel installed in some other repository's venv is not.
    if top.returncode != 0 or len(lines) != 2 or not (Path(lines[0]) / "autoint_cli").is_dir():
        return None
    return lines[1]


def device_name(device) -> str:
    """A human name of ``device``: the GPU model, or the CPU's architecture and processor."""
    import torch

    device = torch.device(device)
    if device.type == "cuda" and torch.cuda.is_available():
        return torch.cuda.get_device_name(device)
    if device.type == "mps":
        return "Apple MPS"
    return f"CPU {platform.machine()} {platform.processor()}".strip()


def stamps(device=None, seed: int | None = None) -> dict:
    """The stamps of this process: ``autoint`` (version), ``git_commit`` (or None), ``torch``,
    ``python``, ``device`` and ``device_name`` (None when no device is given), ``command``
    (shell-quoted) and ``seed``."""
    import torch

    command = _command if _command is not None else ["autoint", *sys.argv[1:]]
    return {
        "autoint": __version__,
        "git_commit": git_commit(),
        "torch": str(torch.__version__),  # TorchVersion would not load with weights_only
        "python": platform.python_version(),
        "device": None if device is None else str(device),
        "device_name": None if device is None else device_name(device),
        "command": shlex.join(command),
        "seed": seed,
    }


def stamp_lines(s: dict) -> str:
    """``key: value`` lines (for a YAML comment header)."""
    return "\n".join(f"{k}: {'null' if v is None else v}" for k, v in s.items())


def stamp_sentence(s: dict) -> str:
    """One footer sentence for tables: 'Made by autoint 0.1.0 (commit 1a2b3c4d), torch …'."""
    commit = f" (commit {s['git_commit'][:12]})" if s.get("git_commit") else ""
    device = f", {s['device']} ({s['device_name']})" if s.get("device") else ""
    return f"Made by autoint {s['autoint']}{commit}, torch {s['torch']}{device}: `{s['command']}`."
