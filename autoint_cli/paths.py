"""The two folders autoint reads and writes outside a run folder, defined once.

- **cache root**: what autoint can rebuild (decoded scenes, the built-in scene, LPIPS weights):
  ``$AUTOINT_CACHE`` (``~`` expanded), else ``$XDG_CACHE_HOME/autoint``, else
  ``~/.cache/autoint``.
- **data root**: where ``autoint download`` unpacks the NeRF datasets and where the presets'
  default ``data.path`` points: ``$AUTOINT_DATA`` (``~`` expanded), else ``datasets`` relative
  to the working directory (the checkout's top-level ``datasets/`` when run from it), holding
  ``nerf_synthetic/<scene>`` and ``nerf_llff_data/<scene>``.

Example::

    >>> from unittest import mock
    >>> with mock.patch.dict(os.environ, {"AUTOINT_DATA": "~/nerf"}):
    ...     data_root() == Path.home() / "nerf"
    True
    >>> with mock.patch.dict(os.environ, {"AUTOINT_DATA": ""}):
    ...     data_root().as_posix()
    'datasets'
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import UserError

CACHE_ENV = "AUTOINT_CACHE"
DATA_ENV = "AUTOINT_DATA"
DEFAULT_DATA_ROOT = Path("datasets")


def _from_env(name: str) -> Path | None:
    value = os.environ.get(name, "").strip()
    return Path(value).expanduser() if value else None


def cache_root() -> Path:
    """The cache root (see the module doc). Raises `UserError` when it, or the nearest folder
    above it that exists, is a file: every cache write would fail there."""
    root = _from_env(CACHE_ENV)
    if root is None:
        xdg = _from_env("XDG_CACHE_HOME")
        root = (xdg or Path.home() / ".cache") / "autoint"
    where = f"{CACHE_ENV}={os.environ[CACHE_ENV]}" if os.environ.get(CACHE_ENV) else str(root)
    for folder in (root, *root.parents):
        if folder.exists():
            if not folder.is_dir():
                raise UserError(f"{where}: {folder} is a file, not a folder (cache root)")
            break
    return root


def data_root() -> Path:
    """The data root (see the module doc): ``$AUTOINT_DATA``, else ``datasets``."""
    return _from_env(DATA_ENV) or DEFAULT_DATA_ROOT
