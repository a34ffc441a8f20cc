"""The models a run config can name (``model:``), and how each is built from the run config.

The only place that tells models apart by name. A new model is one new file: its module, a
`ModelSpec` and a `register` call (the built-in ones are registered at the bottom).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from .model import RenderOptions


@dataclass(frozen=True)
class ModelSpec:
    name: str  # the config's ``model:`` value
    label: str  # the name in tables and messages ("AutoInt")
    section: str | None  # the run config's section holding the model's settings (None: none)
    build: Callable[[object], torch.nn.Module]  # section config (or None) → model
    #: sections per ray as trained (None: a model without sections, nothing to sweep)
    sections: Callable[[object], int | None] = lambda section: None
    sampler: Callable[[object], bool] = lambda section: False  # has a learned sampler
    any_n: Callable[[object], bool] = lambda section: False  # its sampler serves every N
    summary: Callable[[object, int | None], str] | None = None  # one phrase, e.g. 'AutoInt N=8'

    def settings(self, run_cfg) -> object:
        """The model's section of ``run_cfg`` (None when it has none)."""
        return getattr(run_cfg, self.section) if self.section else None

    def model(self, run_cfg) -> torch.nn.Module:
        return self.build(self.settings(run_cfg))

    def n_sections(self, run_cfg) -> int | None:
        return self.sections(self.settings(run_cfg))

    def has_sampler(self, run_cfg) -> bool:
        return self.sampler(self.settings(run_cfg))

    def sampler_serves_any_n(self, run_cfg) -> bool:
        return self.has_sampler(run_cfg) and self.any_n(self.settings(run_cfg))

    def describe(self, run_cfg, n_sections: int | None = None) -> str:
        if self.summary is None:
            return self.label
        return self.summary(self.settings(run_cfg), n_sections)

    def options(self, run_cfg, n_sections: int | None = None, sampler: bool = True):
        """`RenderOptions` for ``run_cfg``'s ``render`` section at ``n_sections`` (None: as
        trained) with or without the sampler; a model without sections gets the defaults."""
        trained = self.n_sections(run_cfg)
        if trained is None:
            return RenderOptions()
        rc = run_cfg.render
        return RenderOptions(
            n_sections=None if n_sections in (None, trained) else n_sections,
            dtype=torch.float64 if rc.precision == "fp64" else None,
            early_stop=rc.early_stop,
            stop_group=rc.stop_group,
            use_sampler=sampler,
        )


_MODELS: dict[str, ModelSpec] = {}


def register(spec: ModelSpec) -> ModelSpec:
    """Make ``model: <spec.name>`` a valid run config; returns the spec."""
    _MODELS[spec.name] = spec
    return spec


def unregister(name: str) -> None:
    _MODELS.pop(name, None)


def model_names() -> tuple[str, ...]:
    return tuple(_MODELS)


def model_spec(name: str) -> ModelSpec:
    """The spec registered under ``name`` (a ``KeyError`` naming the known ones otherwise)."""
    try:
        return _MODELS[name]
    except KeyError:
        raise KeyError(f"model {name!r}: not one of {', '.join(_MODELS)}") from None


def _builtins() -> None:
    from .field import RadianceField
    from .nerf import Nerf

    register(
        ModelSpec(
            "autoint",
            "AutoInt",
            "field",
            RadianceField,
            sections=lambda f: f.n_sections,
            sampler=lambda f: f.use_sampler,
            any_n=lambda f: f.sampler == "quantile",
            summary=lambda f, n: f"AutoInt N={n or f.n_sections}",
        )
    )
    register(
        ModelSpec(
            "nerf",
            "NeRF",
            "nerf",
            Nerf,
            summary=lambda c, n: f"NeRF {c.coarse_samples}+{c.fine_samples} samples",
        )
    )


_builtins()
