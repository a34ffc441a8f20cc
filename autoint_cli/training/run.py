"""A run folder: ``config.yaml`` (the resolved config), ``checkpoints/``, renders and metrics.
Shared by `autoint train`, `render` and `eval`."""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import socket
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..config import dump_config, load_config, to_dict
from ..data import detect_format, load_scene
from ..data.builtin import builtin_format, builtin_path
from ..data.carve import estimate_box
from ..device import pick_device
from ..errors import UserError
from ..fileio import TEMP_PREFIX, write_atomic, write_text
from ..paths import data_path
from ..rays import SceneRaySource
from ..render.registry import model_spec
from ..stamps import stamp_lines, stamps
from .checkpoint import (
    checkpoint_dir,
    checkpoint_step,
    config_differences,
    describe,
    list_checkpoints,
    load_latest,
    remove_temporaries,
    validate_checkpoint,
)
from .config import RunConfig
from .signals import Interrupted

try:  # POSIX; Windows has no fcntl (the lock then uses an O_EXCL file; other commands need none)
    import fcntl
except ImportError:
    fcntl = None

CONFIG_NAME = "config.yaml"
LOCK_NAME = ".lock"  # holds the pid of the `autoint train` writing the folder
PID_LOCK_NAME = ".lock-pid"  # the same, created with O_EXCL where flock is missing
#: flock failures that mean "no flock on this filesystem" (Lustre mounted noflock: ENOSYS;
#: NFS without a lock manager: ENOLCK; others: EOPNOTSUPP, EINVAL), not "locked".
NO_FLOCK = {errno.ENOSYS, errno.EOPNOTSUPP, errno.ENOLCK, errno.EINVAL}

#: Keys that may change when a run is resumed: they extend the run or change how it is run,
#: not what it computes (train.steps with lr_decay_steps=0 stretches the decay horizon).
RESUMABLE_KEYS = (
    "train.steps",
    "train.max_minutes",
    "train.threads",
    "train.log_every",
    "train.logger",
    "train.ckpt_every",
    "train.keep_checkpoints",
    "train.snapshots",
    "device",
)
#: What ``--restart`` deletes: everything a run derives from its config.
DERIVED = ("checkpoints", "renders", "eval")


class RunLock:
    """One `autoint train` per run folder.

    An advisory ``flock`` on ``RUN/.lock`` where the filesystem has one: the kernel drops it
    when the process ends however it ends (kill -9 too), so it is never stale. Where it has none
    (Lustre mounted ``noflock``, some NFS, or no ``fcntl`` at all on Windows): ``RUN/.lock-pid``
    created with ``O_EXCL``, holding "pid host", removed on exit. One left behind by a killed
    process of this host (no such pid any more) is taken over; one from another host is named
    in the error, to be deleted by hand once that run is gone."""

    def __init__(self, folder: Path):
        self.folder, self.fd, self.pid_file = Path(folder), None, None

    def __enter__(self) -> RunLock:
        lock = self.folder / LOCK_NAME
        if lock.is_dir() or lock.is_symlink():  # never follow or clobber: not ours to fix
            what = "a folder" if lock.is_dir() and not lock.is_symlink() else "a symbolic link"
            raise UserError(f"{lock}: is {what}, not the run's lock file (remove it)")
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise UserError(f"{self.folder}: cannot write the run folder ({e.strerror})") from None
        try:
            if fcntl is None:
                raise OSError(errno.ENOSYS, "no fcntl")
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise UserError(f"{self.folder}: in use by autoint train (pid {holder})") from None
        except OSError as e:
            os.close(fd)
            if e.errno not in NO_FLOCK:
                raise UserError(f"{self.folder}: cannot lock it ({e.strerror})") from None
            self._lock_pid_file()
            return self
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.fd = fd
        return self

    def _lock_pid_file(self) -> None:
        path = self.folder / PID_LOCK_NAME
        me = f"{os.getpid()} {socket.gethostname()}\n"
        for _ in range(2):  # a second try after removing a stale file
            try:
                fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                try:
                    holder = path.read_text(errors="replace")
                except FileNotFoundError:
                    continue  # its owner just finished
                if not _stale(holder):
                    pid, _, host = holder.strip().partition(" ")
                    raise UserError(
                        f"{self.folder}: in use by autoint train (pid {pid or 'unknown'} on "
                        f"{host or 'unknown host'}; this filesystem has no flock: if that run "
                        f"is gone, delete {path})"
                    ) from None
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()  # left by a process killed on this host
                continue
            except OSError as e:
                raise UserError(f"{self.folder}: cannot lock it ({e.strerror})") from None
            with os.fdopen(fd, "w") as f:
                f.write(me)
            self.pid_file = path
            return
        raise UserError(f"{self.folder}: cannot lock it ({path} keeps changing)")

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            os.close(self.fd)  # releases the flock; the file stays (deleting it would race)
        if self.pid_file is not None:
            with contextlib.suppress(OSError):
                self.pid_file.unlink()


def _stale(holder: str) -> bool:
    """True if a pid-file lock's holder ("pid host") was a process of this host that is gone."""
    pid, _, host = holder.strip().partition(" ")
    if host != socket.gethostname() or not pid.isdigit() or os.name != "posix":
        return False  # another machine's process (or no way to ask): assume it still runs
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False  # alive, another user's
    return False


def _require_writable(folder: Path, size: int = 0, what: str = "") -> None:
    """Fail now, not after an hour of steps: write (and delete) a file of ``size`` bytes, the
    size of a checkpoint, so a disk that is nearly full or a file size limit (``ulimit -f``)
    is found before anything of the run is written."""
    try:
        with tempfile.TemporaryFile(dir=folder, prefix=TEMP_PREFIX) as f:
            block = b"\0" * min(size, 1 << 20)
            left = size
            while left > 0:
                left -= f.write(block[:left])
            f.flush()
            os.fsync(f.fileno())
    except OSError as e:
        what = what or f"checkpoint files of {size / 2**20:.1f} MiB"
        raise UserError(f"{folder}: cannot write {what} ({e.strerror})") from None


def checkpoint_bytes(cfg: RunConfig) -> int:
    """About the size of one checkpoint of ``cfg``'s model: weights and Adam's two moments in
    float32, plus 1 MiB for the RNG states, config and history. The model is built on the meta
    device, so nothing is allocated."""
    import torch

    with torch.device("meta"):
        params = sum(p.numel() for p in model_spec(cfg.model).model(cfg).parameters())
    return 3 * 4 * params + (1 << 20)


@contextlib.contextmanager
def _terminate_raises() -> Iterator[None]:
    """While the run folder is being set up: SIGTERM raises (so the folder is cleaned up on the
    way out) instead of killing the process with half a run folder written."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, frame):
        raise Interrupted(signum)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        if signal.getsignal(signal.SIGTERM) is stop:  # not if training set SIG_IGN on its way out
            signal.signal(signal.SIGTERM, previous)


def _requested(config, overrides: list[str], run_dir) -> RunConfig:
    saved = Path(run_dir) / CONFIG_NAME if run_dir is not None else None
    if config is None and saved is not None and saved.is_file():
        return load_config(RunConfig, saved, overrides)  # `train --run-dir RUN`: as saved
    return load_config(RunConfig, config, overrides)


def default_run_dir(name: str) -> Path:
    """``runs/<name>``, for a ``name`` that is one plain folder name (never a path that would
    put the run elsewhere: absolute, with a separator, or ``..``)."""
    seps = {os.sep, os.altsep} - {None}
    if not name or name in (".", "..") or any(s in name for s in seps) or "\0" in name:
        raise UserError(
            f"name: {name!r} must be a plain folder name (the run goes in runs/<name>); "
            "use --run-dir to choose a place"
        )
    return Path("runs") / name


@contextlib.contextmanager
def training_run(
    config: str | None, overrides: list[str], run_dir: str | None, restart: bool = False
) -> Iterator[tuple[RunConfig, Path, bool]]:
    """Lock the run folder and yield (cfg, folder, resuming) for `autoint train`.

    A folder with checkpoints resumes when the requested config (``config`` or, without one,
    the saved config; plus ``overrides``) equals the saved one up to `RESUMABLE_KEYS`; any other
    difference is a `UserError` listing the keys. ``restart`` deletes the run's checkpoints,
    renders and eval results and trains from step 0.

    Nothing is written before every check has passed, in this order: the config (parsed and
    validated by `load_config`), the device, then (resuming) the latest checkpoint, every field
    of it (`validate_checkpoint`), then that a checkpoint-sized file can be written; only then
    are the folder, its lock and ``config.yaml`` written and ``--restart``'s deletions made.
    The caller loads and checks the dataset before this (see `Run.train`). Until the first
    checkpoint, a failure (a diverging run, a full disk, SIGTERM) takes back what was written:
    a folder this call created is removed, and in a folder that was there the files it added
    are removed and ``config.yaml`` gets its old bytes back."""
    cfg = _requested(config, overrides, run_dir)
    folder = Path(run_dir) if run_dir else default_run_dir(cfg.name)
    device = pick_device(cfg.device)  # a bogus device, or cuda on a CPU machine: nothing written
    if folder.exists() and not folder.is_dir():
        raise UserError(f"{folder}: is a file, not a run folder")
    created = not folder.exists()
    had = set() if created else {p.name for p in folder.iterdir()}
    old_config = None
    if (folder / CONFIG_NAME).is_file():
        old_config = (folder / CONFIG_NAME).read_bytes()
    resuming = bool(list_checkpoints(folder)) and not restart
    changed: dict = {}
    if resuming:
        if old_config is None:
            raise UserError(f"{folder}: has checkpoints but no {CONFIG_NAME}")
        saved = load_config(RunConfig, folder / CONFIG_NAME)
        changed = config_differences(to_dict(saved), to_dict(cfg))
        fixed = {k: v for k, v in changed.items() if k not in RESUMABLE_KEYS}
        if fixed:
            raise UserError(
                f"{folder}: the requested config differs from its {CONFIG_NAME} in "
                f"{describe(fixed)}; pass --restart to train it anew from step 0, or "
                "use another --run-dir"
            )
        path, state, _ = load_latest(folder)
        validate_checkpoint(
            path, state, to_dict(cfg), device, resume=True
        )  # before config.yaml changes
        del state
    for probe, size, what in (
        (folder, 0, "the run folder"),
        (checkpoint_dir(folder), checkpoint_bytes(cfg), ""),
    ):
        while not probe.exists():  # a fresh run: its nearest existing parent takes the test
            probe = probe.parent
        _require_writable(probe, size, what)

    top = folder  # the topmost folder this call creates (a fresh run's parents too)
    while not top.parent.exists():
        top = top.parent

    def undo() -> None:
        """Take back what this call wrote (called while the run has no checkpoint)."""
        if created:
            shutil.rmtree(top, ignore_errors=True)
            return
        for p in folder.iterdir():
            if p.name not in had and p.name != LOCK_NAME:
                shutil.rmtree(p) if p.is_dir() else p.unlink(missing_ok=True)
        if old_config is not None:
            write_atomic(folder / CONFIG_NAME, old_config)

    with _terminate_raises():
        try:
            with RunLock(folder):
                remove_temporaries(folder)
                if restart:
                    for name in DERIVED:
                        shutil.rmtree(folder / name, ignore_errors=True)
                checkpoint_dir(folder).mkdir(exist_ok=True)
                if not resuming or changed:
                    header = stamp_lines(stamps(device, cfg.train.seed))
                    write_text(folder / CONFIG_NAME, dump_config(cfg, header=header))
                yield cfg, folder, resuming
        except BaseException as e:
            kept = list_checkpoints(folder)
            if not kept:
                with contextlib.suppress(OSError):
                    undo()
            elif isinstance(e, Interrupted) and e.step is None:  # stopped after the loop
                e.step = checkpoint_step(kept[-1])  # (closing the logs): say what is kept
            raise


def note(text: str) -> None:
    """Tell the user something that is not an error (stderr, one line)."""
    print(f"autoint: note: {text}", file=sys.stderr)


def load_run(run_dir: str, overrides: list[str] = ()) -> tuple[RunConfig, dict]:
    """The saved config and latest readable checkpoint (checked to fit the config and to hold
    finite weights; skipped truncated files are noted) of a trained run. Takes no lock:
    checkpoints are replaced atomically, so a run may be read while it trains."""
    folder = Path(run_dir)
    if not (folder / CONFIG_NAME).is_file():
        raise UserError(
            f"{folder}: not a run folder (no {CONFIG_NAME}; train one with `autoint train`)"
        )
    cfg = load_config(RunConfig, folder / CONFIG_NAME, list(overrides))
    path, state, notes = load_latest(folder)
    if state is None:
        raise UserError(f"{folder}: no checkpoint yet (train it first)")
    validate_checkpoint(path, state, to_dict(cfg))
    for text in notes:
        note(text)
    return cfg, state


def scene_box(cfg: RunConfig, scene) -> np.ndarray | None:
    """The box [2, 3] that ``data.aabb`` names for ``scene`` (None: no clipping)."""
    aabb = cfg.data.aabb
    if aabb is None:
        return None
    if aabb == "scene":
        if scene.bounding_box is None:
            raise UserError(
                f"data.aabb: scene: {scene.source} records no bounding box "
                "(give the box as [[x, y, z], [x, y, z]] or use estimate)"
            )
        return np.asarray(scene.bounding_box, np.float32)
    if aabb == "estimate":
        if "alpha" not in scene.extra:
            raise UserError(
                f"data.aabb: estimate: {scene.source} is not a Blender scene (no alpha masks)"
            )
        return estimate_box(scene, scene.extra["alpha"])
    return np.asarray(aabb, np.float32)


def scene_source(cfg: RunConfig, training: bool = True) -> SceneRaySource:
    """Load the run's scene and wrap it as a ray source (rays clipped to ``data.aabb``; for
    ``training`` with ``train.random_background``, random backgrounds behind its pixels)."""
    d = cfg.data
    path, fmt = data_path(d.path), d.format
    if (builtin := builtin_format(path, fmt)) is not None:
        fmt, path = builtin, builtin_path(builtin, size=d.builtin_size, views=d.builtin_views)
    folder = Path(path)
    if fmt == "auto" and folder.is_dir():
        fmt = detect_format(folder)
    random_bg = training and cfg.train.random_background
    masks_wanted = (d.aabb == "estimate" or random_bg) and fmt in ("blender", "transforms")
    alpha = {"keep_alpha": True} if masks_wanted else {}
    scene_options = {k: getattr(d, k) for k in ("near", "far", "ndc", "spherify", "holdout_every")}
    scene = load_scene(path, fmt, d.factor, d.background, **scene_options, **alpha)
    for key in ("near", "far"):  # from the scene's files, unless data.near/far override them
        value = np.asarray(getattr(scene, key), np.float64)
        bad = value[~(np.isfinite(value) & (value >= 0))]
        if bad.size:
            raise UserError(
                f"{scene.source}: {key} {bad.flat[0]:g} is not a finite depth ≥ 0 (set data.{key})"
            )
    if training and not len(scene.splits.get("train", ())):
        raise UserError(f"{scene.source}: no training views (its train split is empty)")
    box = scene_box(cfg, scene)
    masks = scene.extra.pop("alpha", None)  # only the training images keep them
    if random_bg and masks is None:  # after loading: a missing folder gets the loader's error
        raise UserError(
            f"train.random_background: {scene.source} is not a Blender scene (no alpha masks); "
            "set it to false"
        )
    return SceneRaySource(scene, box, masks if random_bg else None)
