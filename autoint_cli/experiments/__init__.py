"""The supplement's experiments beyond rendering, each a pure function of a config dataclass.

Every experiment module exposes the same four names:

- ``Config``: a dataclass (fields with defaults and a trailing doc comment, optional
  ``validate()``), loaded with `autoint_cli.config.load_config`;
- ``run(cfg, device=None, progress=None) -> dict``: trains and evaluates; JSON-serialisable
  except for the ``"arrays"`` entry (numpy arrays for the figure). ``progress(step, total, status)``
  is called as work completes;
- ``tables(result) -> list[Table]``: the metric tables, ``(title, header, rows)`` of strings;
- ``plot(result, path)``: writes the PNG figure (atomically).
"""

from __future__ import annotations

import importlib
from types import ModuleType

# CLI name -> module, in the order ``autoint experiment --help`` lists them.
EXPERIMENTS = {
    "1d": "integral_1d",
    "antiderivative": "antiderivative",
    "multivar": "multivar",
    "ct": "ct",
}


def load(name: str) -> ModuleType:
    """The experiment module for a CLI name (imported lazily: CT pulls in scikit-image)."""
    return importlib.import_module(f"{__name__}.{EXPERIMENTS[name]}")
