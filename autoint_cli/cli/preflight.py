"""What an orchestrator (``compare``, ``reproduce fig6|consistency|samplers``) checks before it
creates OUT or starts a job: every ``autoint train`` it will start gets the checks that
training makes before it writes (its flags, the config file or preset, each ``--set``, the
model's own bounds, the scene), and OUT must be a folder it may create or write. A bad value
is then one line naming it, instead of a failed job's log after OUT was made (or after a
full training of the jobs before it).

Example::

    check_out(Path("runs/compare_lego"))
    check_trainings({"autoint8": ["python", "-m", "autoint_cli", "train", "blender/cpu",
                                  "--set", "field.n_sections=8"]})
"""

from __future__ import annotations

import errno
import json
import os
import stat
from collections.abc import Mapping
from pathlib import Path

from ..errors import UserError


def check_out(out: Path, flag: str = "--out") -> None:
    """A `UserError` naming ``flag`` (empty: the folder alone) unless ``out`` is a folder (or
    can be created as one: every existing part of its path a folder, the nearest one
    writable). Nothing is made."""
    path = Path(os.path.abspath(out))
    flag = f"{flag} {out}" if flag else str(out)
    probe = path
    while True:
        try:
            st = probe.stat()
        except FileNotFoundError:
            if probe.is_symlink():
                raise UserError(f"{flag}: {probe} is a dangling symbolic link") from None
            probe = probe.parent
            continue
        except NotADirectoryError:
            probe = probe.parent  # a file above it: named when the walk reaches it
            continue
        except OSError as e:  # a symlink loop, a name too long, no permission to look
            raise UserError(f"{flag}: {e.strerror}") from None
        break
    if not stat.S_ISDIR(st.st_mode):
        what = "is a file" if probe == path else f"lies below the file {probe}"
        raise UserError(f"{flag}: {what}, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise UserError(f"{flag}: {probe} is not writable ({os.strerror(errno.EACCES)})")


def free_bytes(folder: Path) -> int:
    """Bytes an unprivileged write may still take on the filesystem of ``folder`` (or of the
    nearest folder above it that exists)."""
    folder = Path(os.path.abspath(folder))
    while not folder.is_dir():
        folder = folder.parent
    st = os.statvfs(folder)
    return st.f_bavail * st.f_frsize


def check_free_space(folder: Path, nbytes: int, what: str) -> None:
    """A `UserError` naming ``folder`` when its filesystem has less than ``nbytes`` free."""
    if nbytes <= 0 or not hasattr(os, "statvfs"):
        return
    free = free_bytes(folder)
    if free < nbytes:
        from ..budget import human

        raise UserError(
            f"{folder}: {what} need at least {human(nbytes)}, the disk has {human(free)} free "
            f"({os.strerror(errno.ENOSPC)})"
        )


def train_argv(command: list[str]) -> list[str]:
    """The ``autoint train …`` arguments of a job's command line (after ``-m autoint_cli``)."""
    return command[command.index("train") :]


def check_trainings(commands: Mapping[str, list[str]]) -> None:
    """Check every job's ``autoint train`` command (name → command line) as that training
    checks its input before writing: flags, config, ``--set``, the logger, the model's bounds
    (built on the meta device: nothing allocated) and the scene (loaded once per distinct
    ``data`` section). The `UserError` names the job and the offending file, key or flag."""
    import torch

    from ..presets import resolve_config
    from ..render.registry import model_spec
    from ..training.logs import check_logger
    from ..training.run import _requested as requested_config
    from ..training.run import scene_source
    from .main import build_parser
    from .train import data_overrides

    parser = build_parser()
    scenes: set[str] = set()
    for name, command in commands.items():
        args = parser.parse_args(train_argv(command))
        overrides = data_overrides(args.data) + list(args.overrides)
        overrides += [f"device={args.device}"] if args.device else []
        try:
            cfg = requested_config(resolve_config(args.config), overrides, None)
            check_logger(cfg.train.logger)
            with torch.device("meta"):
                model_spec(cfg.model).model(cfg)  # its own checks (sections, sampler, sizes)
            data = json.dumps(vars(cfg.data), sort_keys=True, default=str)
            if data not in scenes:
                scene_source(cfg)  # a missing or broken scene, before any training
                scenes.add(data)
        except UserError as e:
            raise UserError(f"{name}: {e}") from None
