"""Scene formats: how a folder is recognised and loaded (``data.format``).

The only place that tells formats apart by name. A new format is its loader module plus one
`register_format` call (the built-in ones are registered in `autoint_cli.data`). Detection tries
the formats in registration order, so a format whose marker file another format's folders may
also hold registers after it.

Example::

    >>> fmt = SceneFormat("npz", load=lambda root, factor, **options: ...,
    ...                   detect=lambda root: (root / "scene.npz").is_file(), marker="scene.npz")
    >>> with registered_format(fmt):
    ...     "npz" in format_names()
    True
    >>> "npz" in format_names()
    False
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from .scene import SceneData

#: the format-neutral scene options (`load_scene` keywords, config ``data.<key>``)
NEUTRAL_OPTIONS = ("near", "far", "ndc", "spherify", "holdout_every")


@dataclass(frozen=True)
class SceneFormat:
    name: str  # the config's ``data.format`` value
    load: Callable[..., SceneData]  # (folder, factor=k, **options) → SceneData
    detect: Callable[[Path], bool]  # whether a folder holds a scene of this format
    marker: str  # what `detect` looks for, named in the "not a recognised scene" message
    default_factor: int = 1  # ``data.factor`` when none is given
    #: the neutral options it takes → its loader's keyword for each
    options: dict[str, str] = field(default_factory=lambda: {"near": "near", "far": "far"})


_FORMATS: dict[str, SceneFormat] = {}


def register_format(fmt: SceneFormat) -> SceneFormat:
    """Make ``data.format: <fmt.name>`` valid and let detection find it; returns ``fmt``."""
    _FORMATS[fmt.name] = fmt
    return fmt


@contextmanager
def registered_format(fmt: SceneFormat) -> Iterator[SceneFormat]:
    """`register_format` ``fmt`` for the ``with`` block only (a format defined by a test)."""
    previous = _FORMATS.get(fmt.name)
    register_format(fmt)
    try:
        yield fmt
    finally:
        if previous is None:
            _FORMATS.pop(fmt.name, None)
        else:
            _FORMATS[fmt.name] = previous


def format_names() -> tuple[str, ...]:
    """Every registered format, in detection order."""
    return tuple(_FORMATS)


def scene_format(name: str) -> SceneFormat | None:
    return _FORMATS.get(name)


def formats() -> tuple[SceneFormat, ...]:
    return tuple(_FORMATS.values())
