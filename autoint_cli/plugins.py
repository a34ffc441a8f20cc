"""Extensions from installed packages: entry points that register models, formats, samplers.

A separately installed package extends ``autoint`` without touching it: its metadata names an
object under one of the groups, which the matching registry registers when it loads::

    # the plugin's pyproject.toml
    [project.entry-points."autoint.samplers"]
    log = "autoint_log:LOG"          # a render.samplers.SamplerSpec
    [project.entry-points."autoint.models"]
    mine = "autoint_mine:MINE"       # a render.spec.ModelSpec
    [project.entry-points."autoint.formats"]
    npz = "autoint_npz:NPZ"          # a data.formats.SceneFormat

A plugin that fails to load (an import error, an object of the wrong type) is left out with
one warning line naming it; the built-in ones and the other plugins still register.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from importlib.metadata import entry_points
from typing import Any

MODEL_PLUGINS, FORMAT_PLUGINS, SAMPLER_PLUGINS = (
    "autoint.models",
    "autoint.formats",
    "autoint.samplers",
)


def load_plugins(group: str, kind: type, register: Callable[[Any], Any]) -> list[str]:
    """``register`` the object of every installed entry point of ``group`` that is a ``kind``;
    returns the names registered.

    An entry point whose module is still being imported (a plugin module that imports a
    registry which loads that same plugin, e.g. one module offering a format and a sampler)
    waits, and registers as soon as a later `load_plugins` call finds its module complete: at
    the latest when the import that loads the plugin module returns.

    Example::

        load_plugins("autoint.samplers", SamplerSpec, register)  # ['log']
    """
    names = []
    for point in entry_points(group=group):
        if _initializing(point.module):
            _PENDING.append((group, point, kind, register))
            continue
        if _load(group, point, kind, register):
            names.append(point.name)
    _retry_pending()
    return names


_PENDING: list[tuple] = []  # (group, entry point, kind, register) of modules mid-import


def _initializing(module: str) -> bool:
    """Whether ``module`` is being imported right now (in `sys.modules`, not yet complete)."""
    found = sys.modules.get(module)
    return found is not None and bool(getattr(found.__spec__, "_initializing", False))


def _retry_pending() -> None:
    for item in list(_PENDING):
        if not _initializing(item[1].module):
            _PENDING.remove(item)
            _load(*item)


def _load(group: str, point, kind: type, register: Callable[[Any], Any]) -> bool:
    """Load and register one entry point; a warning line and False when it fails."""
    try:
        obj = point.load()
        if not isinstance(obj, kind):
            raise TypeError(f"{point.value} is a {type(obj).__name__}, not a {kind.__name__}")
        register(obj)
    except Exception as e:  # noqa: BLE001 — a broken plugin must not break autoint
        reason = (str(e).strip().splitlines() or [type(e).__name__])[0]
        print(f"autoint: warning: plugin {point.name!r} ({group}) left out: {reason}",
              file=sys.stderr)  # fmt: skip
        return False
    return True
