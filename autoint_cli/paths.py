"""The two folders autoint reads and writes outside a run folder, defined once.

- **cache root**: what autoint can rebuild (decoded scenes, the built-in scene, LPIPS weights):
  ``$AUTOINT_CACHE`` (``~`` expanded), else ``$XDG_CACHE_HOME/autoint``, else
  ``~/.cache/autoint``.
- **data root**: where ``autoint download`` unpacks the NeRF datasets and where the presets'
  default ``data.path`` points (a relative ``data.path`` in ``datasets/`` is read from the data
  root, `data_path`): ``$AUTOINT_DATA`` (``~`` expanded), else ``datasets`` relative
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
    if not value:
        return None
    try:
        return Path(value).expanduser()
    except RuntimeError:  # ~user of no such user
        raise UserError(
            f"{name}={value}: cannot expand {value.split('/')[0]} (no such user)"
        ) from None


def cache_root() -> Path:
    """The cache root (see the module doc). Raises `UserError` when it, or the nearest folder
    above it that exists, is a file: every cache write would fail there."""
    root = _from_env(CACHE_ENV)
    if root is None:
        xdg = _from_env("XDG_CACHE_HOME")
        root = (xdg or Path.home() / ".cache") / "autoint"
    where = f"{CACHE_ENV}={os.environ[CACHE_ENV]}" if os.environ.get(CACHE_ENV) else str(root)
    for folder in (root, *root.parents):
        try:
            folder.stat()
        except FileNotFoundError:
            if folder.is_symlink():
                raise UserError(
                    f"{where}: {folder} is a dangling symbolic link (cache root)"
                ) from None
            continue
        except NotADirectoryError:
            continue  # a file above it: named when the walk reaches it
        except OSError as e:  # a symlink loop, a name too long
            raise UserError(f"{where}: {folder}: {e.strerror} (cache root)") from None
        if not folder.is_dir():
            raise UserError(f"{where}: {folder} is a file, not a folder (cache root)")
        break
    return root


def data_root() -> Path:
    """The data root (see the module doc): ``$AUTOINT_DATA``, else ``datasets``."""
    return _from_env(DATA_ENV) or DEFAULT_DATA_ROOT


def data_path(path: str) -> str:
    """A config's ``data.path`` as a folder to read: a relative path in ``datasets/`` (the
    presets' defaults) is in the data root, so ``$AUTOINT_DATA`` moves it; any other path is
    itself.

    >>> from unittest import mock
    >>> with mock.patch.dict(os.environ, {"AUTOINT_DATA": "/data/nerf"}):
    ...     data_path("datasets/nerf_synthetic/lego"), data_path("scenes/lego")
    ('/data/nerf/nerf_synthetic/lego', 'scenes/lego')
    """
    parts = Path(path).parts
    if not parts or parts[0] != DEFAULT_DATA_ROOT.name or len(parts) < 2:
        return path
    return str(data_root().joinpath(*parts[1:]))
