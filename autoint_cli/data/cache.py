"""A disk cache of decoded scenes: the composited, downscaled image stack of a scene's files.

Decoding 400 PNGs of 800² costs ~30 s on every train, render and eval; reading the cached float32
arrays back costs well under a second. Entries live in ``<cache>/scenes/<key>.npz`` (``<cache>``:
`autoint_cli.paths.cache_root`, as for the LPIPS weights). The key hashes everything the arrays
depend on: every source file's path, size and mtime, the downscale factor, the background, the
loader's tag and `LOADER_VERSION`, so touching or replacing an image makes a new entry.
Entries are plain ``.npz`` read with ``allow_pickle=False``; a truncated or otherwise unreadable
entry is ignored (and rebuilt), and writes go to a temporary file renamed into place, so a crash
never leaves a half-written entry.

Opt out with ``AUTOINT_SCENE_CACHE=0``. Stacks above ``AUTOINT_SCENE_CACHE_MAX_MB`` (default
4096) are not cached: full-resolution scenes decode as before rather than filling the disk.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..fileio import atomic_path
from ..paths import cache_root

#: Bump when the decoding, compositing or downscaling changes what a loader returns.
LOADER_VERSION = 1


def enabled() -> bool:
    return os.environ.get("AUTOINT_SCENE_CACHE", "1").strip().lower() not in ("0", "false", "no")


def scene_cache_dir() -> Path:
    return cache_root() / "scenes"


def cache_key(paths: Sequence[Path], **params) -> str:
    """Hash of the files' (absolute path, size, mtime) and ``params`` (factor, background…)."""
    files = []
    for p in paths:
        st = Path(p).stat()
        files.append((str(Path(p).resolve()), st.st_size, st.st_mtime_ns))
    blob = json.dumps({"version": LOADER_VERSION, "files": files, **params}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def _note(path: Path, why: str) -> None:
    print(f"autoint: note: scene cache entry {path}: {why}; rebuilding it", file=sys.stderr)


def _drop(path: Path) -> None:
    with contextlib.suppress(OSError):
        shutil.rmtree(path) if path.is_dir() and not path.is_symlink() else path.unlink()


def _read(
    path: Path, n: int, names: tuple[str, ...], shapes: dict[str, tuple] | None = None
) -> dict[str, np.ndarray] | None:
    """The arrays of a cache entry, or None when it is missing or fails a content check (then
    it is deleted, with a note): unreadable, not float32, not finite, or not the shape the
    source files give (``shapes``: {name: shape}; else only the view count ``n`` is known)."""
    if not path.exists() and not path.is_symlink():
        return None
    if not path.is_file():
        _note(path, "not a file")
        _drop(path)
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in names}
    except Exception:  # noqa: BLE001 — truncated zip, bad header, missing member…: rebuild it
        _note(path, "unreadable")
        _drop(path)
        return None
    for k, a in arrays.items():
        want = shapes.get(k) if shapes else None
        why = (
            f"{k} is {a.dtype}, not float32" if a.dtype != np.float32
            else f"{k} has shape {a.shape}, the files give {want}" if want and a.shape != want
            else f"{k} holds {a.shape[0] if a.ndim else 0} views, the files {n}"
            if a.ndim == 0 or a.shape[0] != n
            else f"{k} is not finite" if not np.isfinite(a).all()
            else None
        )  # fmt: skip
        if why:
            _note(path, why)
            _drop(path)
            return None
    return arrays


def max_bytes() -> float:
    """``AUTOINT_SCENE_CACHE_MAX_MB`` in bytes (a bad value: one-line `UserError`)."""
    raw = os.environ.get("AUTOINT_SCENE_CACHE_MAX_MB", "4096")
    try:
        mb = float(raw)
    except ValueError:
        mb = float("nan")
    if not 0 <= mb < float("inf"):
        raise UserError(f"AUTOINT_SCENE_CACHE_MAX_MB: {raw!r} is not a size in MB (a number ≥ 0)")
    return mb * 2**20


def _write(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Atomic (`fileio.atomic_path`); failures are quiet (a read-only or full cache only costs
    the next load its decode time)."""
    try:
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, **arrays)
    except OSError:
        pass


def cached_arrays(
    paths: Sequence[Path],
    names: tuple[str, ...],
    build: Callable[[], dict[str, np.ndarray]],
    shapes: Callable[[], dict[str, tuple]] | None = None,
    **params,
) -> dict[str, np.ndarray]:
    """``build()`` (arrays named ``names``, each [len(paths), ...] float32), or the cached result
    of an earlier call with the same files and ``params``; ``shapes()``: {name: the shape the
    files give} (from their headers), which a cached entry must have."""
    if not enabled():
        return build()
    limit = max_bytes()
    try:
        path = scene_cache_dir() / f"{cache_key(paths, arrays=names, **params)}.npz"
    except OSError:  # a missing source file: let the decoder report it
        return build()
    try:
        want = shapes() if shapes else None
    except Exception:  # noqa: BLE001 — an unreadable header: the decoder will say why
        return build()
    hit = _read(path, len(paths), names, want)
    if hit is not None:
        return hit
    arrays = build()
    if sum(a.nbytes for a in arrays.values()) <= limit:
        _write(path, arrays)
    return arrays
