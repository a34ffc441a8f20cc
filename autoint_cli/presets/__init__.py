"""Preset configs by name: ``blender/lego``, ``llff/fern``, ``builtin``, ``experiments/1d``.

The YAML files live in the repository's top-level ``configs/`` (where people browse and edit
them); building the package (``pip install .``, ``pip wheel .``) copies them into this package
folder (see ``setup.py``), so an installed autoint has them too. Lookup order: this folder
(installed), then the checkout's ``configs/`` (running from source or an editable install).

Example::

    >>> resolve_config("blender/lego").name
    'lego.yaml'
    >>> "llff/fern" in list_presets()
    True
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import UserError

_HERE = Path(__file__).resolve().parent
_CHECKOUT = _HERE.parents[1] / "configs"


def presets_root() -> Path:
    """The folder the presets are read from (installed package data, else the checkout)."""
    if any(_HERE.rglob("*.yaml")):
        return _HERE
    return _CHECKOUT


def list_presets() -> list[str]:
    """Every preset name, sorted: the YAML paths below the root, without ``.yaml``."""
    root = presets_root()
    return sorted(p.relative_to(root).with_suffix("").as_posix() for p in root.rglob("*.yaml"))


def resolve_config(name: str | os.PathLike | None) -> Path | None:
    """A config argument as a file: an existing path is itself; otherwise a preset name
    (``blender/lego`` or ``blender/lego.yaml``). None stays None (the defaults). Raises
    `UserError` naming the closest presets when it is neither."""
    if name is None or Path(name).exists():  # a folder is load_config's error to name
        return None if name is None else Path(name)
    text = str(name).removesuffix(".yaml")
    preset = presets_root() / f"{text}.yaml"
    if preset.is_file():
        return preset
    import difflib

    close = difflib.get_close_matches(text, list_presets(), n=3, cutoff=0.5)
    hint = f" (did you mean {', '.join(close)}?)" if close else " (`autoint configs` lists them)"
    raise UserError(f"{name}: config file not found and not a preset name{hint}")
