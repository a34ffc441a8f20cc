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

import hashlib
import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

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


def _read(path: Path, n: int, names: tuple[str, ...]) -> dict[str, np.ndarray] | None:
    """The arrays of a cache entry, or None when it is missing, unreadable or inconsistent."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in names}
    except FileNotFoundError:
        return None
    except Exception:  # truncated zip, bad header, missing member…: rebuild it
        path.unlink(missing_ok=True)
        return None
    if any(a.dtype != np.float32 or a.shape[0] != n for a in arrays.values()):
        path.unlink(missing_ok=True)
        return None
    return arrays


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
    **params,
) -> dict[str, np.ndarray]:
    """``build()`` (arrays named ``names``, each [len(paths), ...] float32), or the cached result
    of an earlier call with the same files and ``params``."""
    if not enabled():
        return build()
    try:
        path = scene_cache_dir() / f"{cache_key(paths, arrays=names, **params)}.npz"
    except OSError:  # a missing source file: let the decoder report it
        return build()
    hit = _read(path, len(paths), names)
    if hit is not None:
        return hit
    arrays = build()
    limit = float(os.environ.get("AUTOINT_SCENE_CACHE_MAX_MB", "4096")) * 2**20
    if sum(a.nbytes for a in arrays.values()) <= limit:
        _write(path, arrays)
    return arrays
