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

    Example::

        load_plugins("autoint.samplers", SamplerSpec, register)  # ['log']
    """
    names = []
    for point in entry_points(group=group):
        try:
            obj = point.load()
            if not isinstance(obj, kind):
                raise TypeError(f"{point.value} is a {type(obj).__name__}, not a {kind.__name__}")
            register(obj)
        except Exception as e:  # noqa: BLE001 — a broken plugin must not break autoint
            reason = (str(e).strip().splitlines() or [type(e).__name__])[0]
            print(f"autoint: warning: plugin {point.name!r} ({group}) left out: {reason}",
                  file=sys.stderr)  # fmt: skip
            continue
        names.append(point.name)
    return names
