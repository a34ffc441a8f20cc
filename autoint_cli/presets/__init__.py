"""Preset configs by name: ``blender/paper``, ``llff/cpu``, ``builtin``, ``experiments/1d``.

The YAML files live in this package folder and ship with it as package data (the checkout's
top-level ``configs`` is a link to this folder, for browsing). A preset's leading ``#`` comment
lines are its description (`describe`). Presets compose with ``base:`` (see
`autoint_cli.config.read_config`); a preset that is nothing but ``base: OTHER`` is an *alias*,
a former name kept working (`aliases`).

Example::

    >>> resolve_config("blender/paper").name
    'paper.yaml'
    >>> aliases()["blender/lego_cpu"]
    'blender/cpu'
    >>> "llff/cpu" in list_presets()
    True
"""

from __future__ import annotations

import os
from pathlib import Path

import yaml

from ..catalog import DATA_FOLDERS, paper_scenes
from ..errors import UserError
from ..paths import data_root

_HERE = Path(__file__).resolve().parent


def presets_root() -> Path:
    """The folder the presets are read from: this package folder."""
    return _HERE


def list_presets() -> list[str]:
    """Every preset name, sorted: the YAML paths below the root, without ``.yaml``."""
    return sorted(p.relative_to(_HERE).with_suffix("").as_posix() for p in _HERE.rglob("*.yaml"))


def find_preset(name: str) -> Path | None:
    """The file of the preset ``name`` (``blender/paper`` or ``blender/paper.yaml``), or None."""
    text = str(name).removesuffix(".yaml")
    preset = _HERE / f"{text}.yaml"
    inside = preset.resolve().is_relative_to(_HERE)  # `../x` is no preset name
    return preset if inside and preset.is_file() else None


def describe(name: str) -> str:
    """A preset's description: its leading ``#`` comment lines, joined into one paragraph."""
    lines = []
    with open(_HERE / f"{name}.yaml", encoding="utf-8") as f:
        for line in f:
            if not line.startswith("#"):
                break
            lines.append(line.lstrip("#").strip())
    return " ".join(lines)


def aliases() -> dict[str, str]:
    """Former preset names: {alias: preset} for each preset that is only ``base: preset``."""
    out = {}
    for name in list_presets():
        data = yaml.safe_load((_HERE / f"{name}.yaml").read_text(encoding="utf-8"))
        if isinstance(data, dict) and set(data) == {"base"} and find_preset(str(data["base"])):
            out[name] = str(data["base"]).removesuffix(".yaml")
    return out


def resolve_config(name: str | os.PathLike | None) -> Path | None:
    """A config argument as a file: an existing path is itself; otherwise a preset name
    (``blender/paper`` or ``blender/paper.yaml``). None stays None (the defaults). Raises
    `UserError` naming the closest presets when it is neither."""
    if name is None or Path(name).exists():  # a folder is load_config's error to name
        return None if name is None else Path(name)
    preset = find_preset(str(name))
    if preset is not None:
        return preset
    text = str(name).removesuffix(".yaml")
    raise UserError(f"{name}: config file not found and not a preset name{_hint(text)}")


def _hint(text: str) -> str:
    """What to try instead of the unknown config ``text``."""

    dataset, _, scene = text.partition("/")
    if dataset in DATA_FOLDERS and scene in paper_scenes(dataset):  # a former per-scene preset
        folder = data_root() / DATA_FOLDERS[dataset] / scene
        return f" (use {dataset}/paper --data {folder.as_posix()}, or {dataset}/cpu)"
    import difflib

    close = difflib.get_close_matches(text, list_presets(), n=3, cutoff=0.5)
    return f" (did you mean {', '.join(close)}?)" if close else " (`autoint configs` lists them)"
