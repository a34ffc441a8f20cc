"""The models a run config can name (``model:``), and everything the other layers ask of one.

The only place that tells models apart by name. A new model is one new module: its
``nn.Module`` (the contract in `model.py`), its settings dataclass, a `ModelSpec` and a
`register` call (the built-in ones are registered at the bottom). Vocabulary:

- *name*: the config's ``model:`` value (``autoint``, ``nerf``);
- *section*: the run config's key holding the model's settings; the run config holds only the
  chosen model's section, typed by ``config`` (``autoint`` keeps the historical key ``field``);
- *label*: the model in tables and messages ("AutoInt").
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from ..plugins import MODEL_PLUGINS, load_plugins
from .spec import ModelSpec, Sections

__all__ = ["ModelSpec", "Sections", "model_names", "model_spec", "model_specs", "register"]
__all__ += ["registered"]

_MODELS: dict[str, ModelSpec] = {}


def register(spec: ModelSpec) -> ModelSpec:
    """Make ``model: <spec.name>`` a valid run config; returns the spec."""
    _MODELS[spec.name] = spec
    return spec


@contextlib.contextmanager
def registered(spec: ModelSpec) -> Iterator[ModelSpec]:
    """`register` ``spec`` for the ``with`` block only (whatever was registered under its name
    before comes back afterwards): a model defined by a test or a script."""
    previous = _MODELS.get(spec.name)
    register(spec)
    try:
        yield spec
    finally:
        if previous is None:
            _MODELS.pop(spec.name, None)
        else:
            _MODELS[spec.name] = previous


def model_names() -> tuple[str, ...]:
    return tuple(_MODELS)


def model_specs() -> tuple[ModelSpec, ...]:
    return tuple(_MODELS.values())


def model_spec(name: str) -> ModelSpec:
    """The spec registered under ``name`` (a ``KeyError`` naming the known ones otherwise)."""
    try:
        return _MODELS[name]
    except KeyError:
        raise KeyError(f"model {name!r}: not one of {', '.join(_MODELS)}") from None


def _builtins() -> None:
    from .field import AUTOINT
    from .nerf import NERF

    register(NERF)  # the baseline first, as in the paper's tables
    register(AUTOINT)


_builtins()


def load_installed() -> list[str]:
    """Register the models installed packages offer (entry points ``autoint.models``)."""
    return load_plugins(MODEL_PLUGINS, ModelSpec, register)


load_installed()
