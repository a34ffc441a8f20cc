"""The samplers a run config can name (``sampler.kind``), as `render.registry` holds the models.

A new sampler is one module: its `Sampler` subclass, its settings (a `SamplerConfig` subclass
whose ``kind`` default is its name) and one `register` call — here for the built-in ones, in
the module itself for a script's or a test's (`registered`), or through the ``autoint.samplers``
entry point for an installed package.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from ...plugins import SAMPLER_PLUGINS, load_plugins
from .base import _REGISTERED, Sampler, SamplerConfig, SamplerSpec
from .coarse_fine import CoarseFineConfig, CoarseFineSampler
from .grid import GridConfig, GridSampler
from .hierarchical import HierarchicalConfig, HierarchicalSampler
from .network import PaperConfig, QuantileConfig, QuantileNetwork, SamplingNetwork
from .occupancy import OccupancyConfig, OccupancySampler
from .uniform import UniformConfig, UniformSampler


def register(spec: SamplerSpec) -> SamplerSpec:
    """Make ``sampler.kind: <spec.kind>`` a valid run config; returns the spec."""
    _REGISTERED[spec.kind] = spec
    return spec


@contextlib.contextmanager
def registered(spec: SamplerSpec) -> Iterator[SamplerSpec]:
    """`register` ``spec`` for the ``with`` block only (a sampler defined by a test or script)."""
    previous = _REGISTERED.get(spec.kind)
    register(spec)
    try:
        yield spec
    finally:
        if previous is None:
            _REGISTERED.pop(spec.kind, None)
        else:
            _REGISTERED[spec.kind] = previous


def sampler_names() -> tuple[str, ...]:
    return tuple(_REGISTERED)


def sampler_specs() -> tuple[SamplerSpec, ...]:
    return tuple(_REGISTERED.values())


def sampler_spec(kind: str) -> SamplerSpec:
    """The spec registered under ``kind`` (a ``KeyError`` naming the known ones otherwise)."""
    try:
        return _REGISTERED[kind]
    except KeyError:
        raise KeyError(f"sampler {kind!r}: not one of {', '.join(_REGISTERED)}") from None


def build_sampler(settings: SamplerConfig, n: int) -> Sampler:
    """The sampler of ``settings`` (its ``kind``) for a model trained at N = ``n``."""
    return sampler_spec(settings.kind).build(settings, n)


def untrained_kinds() -> tuple[str, ...]:
    """The kinds that place posts untrained (`Sampler.untrained`, uniform left out): any
    AutoInt run can render with them, e.g. ``("hierarchical",)``."""
    return tuple(
        k for k, s in _REGISTERED.items() if s.build.untrained and s.build.places and k != "uniform"
    )


def untrained_sampler(kind: str, n: int) -> Sampler:
    """The sampler ``kind`` (one of `untrained_kinds`) at its default settings for a model
    trained at N = ``n``, to render with in place of the run's
    (``FieldRenderOptions(sampler=…)``).

    Example::

        opts = dataclasses.replace(run.options(), sampler=untrained_sampler("hierarchical", 8))
        run.model.render(rays, bg, opts).evals_per_ray  # 9 posts + 17 coarse evaluations
    """
    if kind not in untrained_kinds():
        raise KeyError(f"sampler {kind!r}: not one of the untrained {', '.join(untrained_kinds())}")
    return build_sampler(default_settings(kind), n)


def default_settings(kind: str) -> SamplerConfig:
    """The default settings of the sampler ``kind``."""
    return sampler_spec(kind).config()


for _spec in (
    SamplerSpec("uniform", UniformConfig, UniformSampler, "equal intervals, nothing learned"),
    SamplerSpec("paper", PaperConfig, SamplingNetwork, "the paper's sampling network, its N"),
    SamplerSpec("quantile", QuantileConfig, QuantileNetwork, "a sampling network, any N"),
    SamplerSpec("hierarchical", HierarchicalConfig, HierarchicalSampler, "the probe's quantiles"),
    SamplerSpec("grid", GridConfig, GridSampler, "a density grid fed by the probe"),
    SamplerSpec("coarse-fine", CoarseFineConfig, CoarseFineSampler, "NeRF's coarse + fine"),
    SamplerSpec("occupancy", OccupancyConfig, OccupancySampler, "an occupancy grid, marched"),
):
    register(_spec)


def load_installed() -> list[str]:
    """Register the samplers installed packages offer (entry points ``autoint.samplers``)."""
    return load_plugins(SAMPLER_PLUGINS, SamplerSpec, register)


load_installed()
