"""`ModelSpec`: what the other layers ask of a model, in one record (see `registry`).

Kept apart from the registry so a model's module can define its spec without importing the
registry (which imports the built-in models).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

from .model import RenderOptions
from .samplers import SamplerConfig, sampler_spec


@dataclass(frozen=True)
class Sections:
    """How a sectioned model's evaluation render can be swept over N (``autoint eval
    --sections``, ``--speed``)."""

    trained: int  # N as trained
    sampler: bool = False  # a learned sampler places the posts (at the trained N at least)
    any_n: bool = False  # that sampler serves every N (else uniform posts at another N)


def _no_options(settings, render, n_sections, sampler) -> RenderOptions:
    return RenderOptions()


@dataclass(frozen=True)
class ModelSpec:
    name: str  # the config's ``model:`` value
    label: str  # the name in tables and messages ("AutoInt")
    config: type | None  # the dataclass of the model's settings (None: it has none)
    build: Callable[[Any], torch.nn.Module]  # settings (or None) → untrained model
    section: str | None = None  # the run config's key of ``config`` (None: ``name``)
    #: the model's own keys of the run config's ``render:`` section (a dataclass; None: none):
    #: a run of this model has them, a run of another model ignores them
    render_config: type | None = None
    #: (settings, run config's ``render`` section, N or None for as trained, sampler on) → the
    #: `RenderOptions` (or the model's subclass of it) its ``render`` takes
    render_options: Callable[[Any, Any, int | None, bool], RenderOptions] = _no_options
    sections: Callable[[Any], Sections | None] = lambda settings: None  # None: nothing to sweep
    summary: Callable[[Any, int | None], str] | None = None  # one phrase, e.g. 'AutoInt N=8'
    #: hidden width of the model's matmuls: the plain matmul `autoint eval --speed` compares
    #: its achieved GFLOP/s with (None: no comparison)
    flop_width: Callable[[Any], int] | None = None
    #: the `reproduce` table methods it contributes: method name → ``--set`` items
    #: (None: one method, its name, ``model=<name>``)
    table_methods: Callable[[], dict[str, tuple[str, ...]]] | None = None

    @property
    def key(self) -> str | None:
        """The run config's section of this model (None: it has no settings)."""
        if self.config is None:
            return None
        return self.section or self.name

    @property
    def checkpoint_keys(self) -> tuple[str, ...]:
        """Dotted config prefixes that decide what the weights mean: a checkpoint only loads
        into a config that agrees with the one it was saved with on these."""
        return ("model",) + ((f"{self.key}.",) if self.key else ())

    def settings(self, run_cfg) -> object:
        """The model's section of ``run_cfg`` (None when it has none)."""
        return getattr(run_cfg, self.key) if self.key else None

    def model(self, run_cfg) -> torch.nn.Module:
        return self.build(self.settings(run_cfg))

    def sweep(self, run_cfg) -> Sections | None:
        """How ``run_cfg``'s model can be swept over N; with a ``sampler`` in its settings,
        whether that sampler follows the scene and serves every N."""
        settings = self.settings(run_cfg)
        sweep = self.sections(settings)
        sampler = getattr(settings, "sampler", None)
        if sweep is None or not isinstance(sampler, SamplerConfig):
            return sweep
        spec = sampler_spec(sampler.kind)
        return dataclasses.replace(sweep, sampler=spec.places, any_n=spec.places and spec.any_n)

    def n_sections(self, run_cfg) -> int | None:
        sweep = self.sweep(run_cfg)
        return None if sweep is None else sweep.trained

    def has_sampler(self, run_cfg) -> bool:
        sweep = self.sweep(run_cfg)
        return sweep is not None and sweep.sampler

    def sampler_serves_any_n(self, run_cfg) -> bool:
        sweep = self.sweep(run_cfg)
        return sweep is not None and sweep.sampler and sweep.any_n

    def describe(self, run_cfg, n_sections: int | None = None) -> str:
        if self.summary is None:
            return self.label
        return self.summary(self.settings(run_cfg), n_sections)

    def options(self, run_cfg, n_sections: int | None = None, sampler: bool = True):
        """The render options of ``run_cfg`` at ``n_sections`` (None: as trained), with or
        without the sampler; a model without its own gets the defaults."""
        return self.render_options(self.settings(run_cfg), run_cfg.render, n_sections, sampler)

    def methods(self) -> dict[str, tuple[str, ...]]:
        """The `reproduce` table methods of this model: name → ``--set`` items."""
        if self.table_methods is None:
            return {self.name: (f"model={self.name}",)}
        return self.table_methods()
