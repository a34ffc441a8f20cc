"""One-file checkpoints (model, optimiser, scheduler, step, RNG states, config), written
atomically so a crash or kill -9 mid-write never leaves a corrupt "latest" behind."""

from __future__ import annotations

import io
import os
import re
from pathlib import Path

import torch

from ..errors import UserError
from ..fileio import write_atomic

_NAME = re.compile(r"^step-(\d+)\.pt$")


def checkpoint_dir(run_dir: str | os.PathLike) -> Path:
    return Path(run_dir) / "checkpoints"


def save_checkpoint(run_dir, step: int, state: dict, keep: int = 3) -> Path:
    """Write ``checkpoints/step-<step>.pt`` atomically and keep the newest ``keep`` files."""
    folder = checkpoint_dir(run_dir)
    path = folder / f"step-{step:08d}.pt"
    buf = io.BytesIO()
    torch.save({**state, "step": step}, buf)
    write_atomic(path, buf.getvalue())
    for old in list_checkpoints(run_dir)[:-keep]:
        old.unlink(missing_ok=True)
    return path


def list_checkpoints(run_dir) -> list[Path]:
    """Checkpoint files of a run, oldest first."""
    folder = checkpoint_dir(run_dir)
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _NAME.match(p.name))]
    return [p for _, p in sorted(found)]


def load_checkpoint(path: str | os.PathLike, map_location="cpu") -> dict:
    """Load a checkpoint; a truncated or foreign file is a `UserError` naming it."""
    try:
        state = torch.load(path, map_location=map_location, weights_only=False)
    except FileNotFoundError:
        raise UserError(f"{path}: no such checkpoint") from None
    except Exception as e:  # pickle/zip errors: a corrupt file
        raise UserError(f"{path}: not a readable checkpoint ({type(e).__name__})") from None
    if not isinstance(state, dict) or "model" not in state or "step" not in state:
        raise UserError(f"{path}: not an autoint checkpoint (no model/step)")
    return state


def latest_checkpoint(run_dir) -> Path | None:
    found = list_checkpoints(run_dir)
    return found[-1] if found else None
