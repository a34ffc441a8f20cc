"""The model contract: what the trainer, the renderer and the runs layer ask of a model.

A model is a ``torch.nn.Module`` with

- ``render_train(rays, background, generator) -> TrainOutput`` (grad mode, the training
  render; ``forward`` is the same call, so DDP can wrap the model);
- ``render(rays, background, options) -> RenderOutput`` (no gradients, the evaluation render,
  configured by a `RenderOptions` or the model's own subclass of it; a model raises
  ``ValueError`` for an option it cannot honour instead of ignoring it);
- optionally ``param_groups(lr)`` (optimiser groups) and ``flops_per_ray(options)`` (matmul
  FLOPs of one evaluation-render ray; default: every Linear layer once per nominal evaluation);
- optionally ``prepare_training(sample)`` (a fresh run's start; ``sample(n)`` draws ``n``
  training rays, the same on every rank) and ``after_step(all_max)`` (after every optimiser step;
  ``all_max(t)`` maximises a tensor over the ranks in place) — AutoInt's grid sampler keeps
  its density grid with them.

`registry.py` maps the config's ``model:`` to the class that implements this, its settings
dataclass and its render options.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import torch
from torch import Tensor

from ..engine.blocks import Linear as JetLinear
from ..rays import Rays


@dataclass(frozen=True)
class RenderOptions:
    """How to run an evaluation render; the defaults render a model as trained.

    The base class has what every model honours; a model with settings of its own (AutoInt:
    sections, precision, early termination, sampler on/off) subclasses it
    (`render.field.FieldRenderOptions`); a model given settings it does not have raises
    ``ValueError`` naming them (see `unsupported`)."""

    #: also return each ray's sample distances and compositing weights (`RenderOutput.samples`)
    keep_samples: bool = False


def unsupported(options: RenderOptions, supported: type = RenderOptions) -> list[str]:
    """Names of the settings in ``options`` that a model taking ``supported`` options cannot
    honour: fields set away from their defaults that ``supported`` does not declare."""
    known = {f.name for f in dataclasses.fields(supported)}
    return [
        f.name
        for f in dataclasses.fields(options)
        if f.name not in known and getattr(options, f.name) != f.default
    ]


AS_TRAINED = RenderOptions()  # the default: render the model as trained


@dataclass
class TrainOutput:
    """The training render of a batch of rays (differentiable)."""

    colors: dict[str, Tensor]  # name → [n_rays, 3]; each enters the loss as an MSE; "rgb" first
    acc: Tensor  # [n_rays] accumulated opacity
    depth: Tensor  # [n_rays] expected depth
    losses: dict[str, Tensor] = field(default_factory=dict)  # name → 0-dim, already weighted
    extras: dict[str, Tensor] = field(default_factory=dict)  # e.g. posts [n_rays, N+1]

    @property
    def rgb(self) -> Tensor:  # [n_rays, 3] the rendered colour
        return self.colors["rgb"]


@dataclass
class RenderOutput:
    """The evaluation render of a batch of rays: what every model returns, plus a model's own
    ``totals`` and ``settings`` (AutoInt: ``totals["negative_sections"]``, the sections with
    ΔΦσ < 0; ``settings["n_sections"]`` and ``settings["sampler"]``, whether a sampler that
    follows the scene placed them)."""

    rgb: Tensor  # [n_rays, 3]
    depth: Tensor  # [n_rays]
    acc: Tensor  # [n_rays]
    evals_per_ray: int  # nominal network evaluations per ray
    evals_per_ray_actual: Tensor  # 0-dim float: mean over the rays of the evaluations made
    totals: dict[str, Tensor] = field(default_factory=dict)  # name → 0-dim count over the rays
    settings: dict[str, Any] = field(default_factory=dict)  # name → what the render used
    #: with ``keep_samples``: the sample distances [n_rays, P] (`samplers.RaySamples.t`) and
    #: the compositing weight of each interval [n_rays, S] (AutoInt: S = P − 1 sections; NeRF:
    #: S = P, its last interval open-ended)
    samples: Tensor | None = None
    weights: Tensor | None = None


@runtime_checkable
class Model(Protocol):
    def render_train(
        self, rays: Rays, background, generator: torch.Generator | None = None
    ) -> TrainOutput: ...

    def render(self, rays: Rays, background=None, options: RenderOptions = ...) -> RenderOutput: ...

    def forward(self, rays: Rays, background, generator=None) -> TrainOutput: ...


def train_output(out: dict[str, Tensor], colors: tuple[str, ...] = ("rgb",)) -> TrainOutput:
    """A `TrainOutput` from a render dict: the ``colors`` keys enter the loss, 0-dim
    ``loss_<name>`` entries are extra loss terms, other entries (``posts``…) are extras."""
    losses = {k[5:]: v for k, v in out.items() if k.startswith("loss_")}
    known = {*colors, "acc", "depth"}
    extras = {k: v for k, v in out.items() if k not in known and not k.startswith("loss_")}
    return TrainOutput({k: out[k] for k in colors}, out["acc"], out["depth"], losses, extras)


@torch.no_grad()
def render_rays(
    model: torch.nn.Module,
    rays: Rays,
    background,
    chunk: int,
    options: RenderOptions = AS_TRAINED,
) -> RenderOutput:
    """Evaluation render of any number of rays in chunks of ``chunk``: per-ray outputs
    concatenated, ``totals`` summed, ``evals_per_ray_actual`` the mean over all rays (one
    device→host wait per chunk).

    Example::

        out = render_rays(model, rays, torch.ones(3), 8192)
        out.rgb  # [n_rays, 3]
    """
    outs, actual = [], 0.0
    for i in range(0, len(rays), chunk):
        part = rays[i : i + chunk]
        o = model.render(part, background, options)
        outs.append(o)
        actual += float(o.evals_per_ray_actual) * len(part)
    if not outs:
        raise ValueError("render_rays: no rays")
    kept = outs[0].samples is not None
    return RenderOutput(
        torch.cat([o.rgb for o in outs]),
        torch.cat([o.depth for o in outs]),
        torch.cat([o.acc for o in outs]),
        outs[0].evals_per_ray,
        torch.tensor(actual / len(rays)),
        {k: sum(o.totals[k] for o in outs) for k in outs[0].totals},
        outs[0].settings,
        torch.cat([o.samples for o in outs]) if kept else None,
        torch.cat([o.weights for o in outs]) if kept else None,
    )


def linear_flops(module: torch.nn.Module) -> int:
    """2 × multiply-adds of every Linear layer in ``module`` for one input point."""
    return sum(
        2 * m.in_features * m.out_features
        for m in module.modules()
        if isinstance(m, torch.nn.Linear | JetLinear)
    )


def flops_per_ray(model: torch.nn.Module, options: RenderOptions, evals_per_ray: int) -> float:
    """Matmul FLOPs per ray of ``model``'s evaluation render with ``options`` (activations and
    compositing excluded): the model's own ``flops_per_ray`` where it has one, else every
    Linear layer once per nominal evaluation."""
    own = getattr(model, "flops_per_ray", None)
    if own is not None:
        return float(own(options))
    return float(linear_flops(model) * evals_per_ray)
