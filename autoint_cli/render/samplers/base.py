"""The sampler protocol: where along each ray a model evaluates its networks.

After nerfacc's estimators: one base class (`Sampler`), one module per sampler, one settings
dataclass per sampler (the run config's ``sampler:`` section, picked by its ``kind``), one
registry (`registry`). A model that takes a sampler (AutoInt, NeRF) builds it from that section
and asks it, per batch of rays, for distances along each ray.

**Samples and posts are one object** (`RaySamples`): sorted distances ``t`` [n_rays, P] along
each ray, near ≤ t_0 ≤ … ≤ t_{P−1} ≤ far. Asked for N, a sampler returns N + 1 distances (some
return more: `Sampler.points`). The models read them two ways, as nerfacc's ``RaySamples`` holds
interval starts and ends:

- AutoInt reads them as **posts**: the N + 1 boundaries of N sections [t_i, t_{i+1}]; Φ is
  evaluated at each post and a section's optical depth is ΔΦσ across it.
- NeRF reads them as **points with intervals**: point t_i owns [t_i, t_{i+1}] (δ_i their
  distance; the last point's interval is open, δ = 10¹⁰), quadrature α_i = 1 − exp(−σ(t_i)·δ_i).

**Variable spans** (a ray with fewer samples, or none): `Sampler.narrow` may shrink each ray's
[near, far] (far = near: an empty ray, rendered as background with no network call); a sampler
whose rays need different sample counts pads each ray by repeating its last distance (zero-length
intervals add nothing in either reading) and marks the real ones in ``RaySamples.valid``. A
point-reading model (NeRF) evaluates the valid points only and takes σ = 0 at the others, so a
sampler may also mark points in empty space invalid (the occupancy grid: a step whose cell is
empty); with ``RaySamples.stop`` > 0 it also stops each ray once its transmittance is below
``stop`` (early termination). The posts of AutoInt are all valid.

**The probe** (`Probe`): a sampler that looks at the field first (hierarchical, grid, NeRF's
coarse/fine) calls ``probe(rays, t)`` → τ [n_rays, P−1], the model's optical depth of each
interval [t_i, t_{i+1}] (AutoInt: ΔΦσ of its density network; NeRF: its coarse network's
quadrature). One probe point costs one network evaluation. The probe may keep what it computes
(NeRF keeps the coarse render for its loss), so a sampler calls it outside ``torch.no_grad``,
at most once per `sample` and on all of that call's rays, and detaches the result itself.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ...config import ConfigValueError
from ...rays import Rays
from ..sampling import uniform_posts

#: (rays [n_rays], t [n_rays, P]) → τ [n_rays, P−1]: the model's optical depth of each interval
Probe = Callable[[Rays, Tensor], Tensor]
#: n → n training rays (the same on every rank), drawn at a fresh run's start
RaySampleFn = Callable[[int], Rays]
#: maximises a tensor over the ranks of a data-parallel run, in place
AllMax = Callable[[Tensor], None]


@dataclass
class RaySamples:
    """Distances along a batch of rays (see the module for how the models read them).

    t: Tensor  # [n_rays, P] sorted, in [near, far]
    valid: Tensor | None  # [n_rays, P] bool, the real distances (None: all; padding repeats
    #                       the ray's last distance)
    stop: float  # > 0: the model stops each ray once its transmittance is below it

    Example::

        s = RaySamples(torch.tensor([[2.0, 3.0, 6.0]]))
        s.deltas  # tensor([[1., 3.]]): the N sections (AutoInt) / closed intervals (NeRF)
    """

    t: Tensor
    valid: Tensor | None = None
    stop: float = 0.0  # early termination the sampler asks of the model: T < stop ends a ray

    @property
    def deltas(self) -> Tensor:
        """Interval lengths t_{i+1} − t_i [n_rays, P−1]."""
        return self.t[:, 1:] - self.t[:, :-1]

    @property
    def mids(self) -> Tensor:
        """Interval midpoints [n_rays, P−1]."""
        return 0.5 * (self.t[:, 1:] + self.t[:, :-1])


_REGISTERED: dict[str, SamplerSpec] = {}  # kind → spec (`registry` fills it)


@dataclass
class SamplerConfig:
    """The run config's ``sampler:`` section: ``kind`` picks the sampler, the other keys are its
    settings (each sampler's subclass of this). The loader builds the subclass of ``kind``."""

    kind: str = "uniform"  # the sampler: a registered kind (its settings: the section below)

    @classmethod
    def resolve_config(cls, data: dict) -> tuple[type, dict]:
        """The settings dataclass of ``data``'s ``kind`` (the config loader's hook), and
        ``data`` without the settings only other kinds have: a preset's ``width`` of the paper's
        network is ignored by ``--set field.sampler.kind=grid``, as another model's section
        is ignored by a run; a key no sampler has stays, for the loader to name."""
        kind = data.get("kind", cls.kind if cls is not SamplerConfig else None)
        if not isinstance(kind, str) or kind not in _REGISTERED:
            raise ConfigValueError("kind", f"must be one of {', '.join(_REGISTERED)}")
        config = _REGISTERED[kind].config
        own = {f.name for f in dataclasses.fields(config)}
        others = {f.name for s in _REGISTERED.values() for f in dataclasses.fields(s.config)}
        return config, {k: v for k, v in data.items() if k in own or k not in others}

    def validate(self) -> None:
        """Impossible settings raise `ConfigValueError` (a sampler's subclass adds its own)."""


class Sampler(nn.Module):
    """The base of every sampler: uniform posts, no state, no hooks.

    A sampler is an ``nn.Module``: its parameters train with the model's (at ``lr_scale`` times
    the model's learning rate) and its parameters and buffers travel in the model's checkpoint.
    ``n`` is the model's N as trained (the N a sampler with a network of fixed width serves).
    """

    #: whether `sample` calls the probe (NeRF then trains a second, probe network)
    probes: bool = False
    #: whether the posts follow the scene (False: uniform; `autoint eval` sweeps sampler on/off)
    places: bool = True
    #: whether it serves every N (else only the N it was built with)
    any_n: bool = True
    #: how the model reads the distances: "posts" (AutoInt) or "points" (NeRF sets it)
    reads: str = "posts"
    #: whether it works untrained (nothing learned, no state kept): a render may put it in
    #: place of the one a run trained (`registry.untrained_sampler`)
    untrained: bool = False

    def __init__(self, settings: SamplerConfig, n: int):
        super().__init__()
        self.settings, self.n = settings, n

    @property
    def lr_scale(self) -> float:
        """The learning rate of this sampler's parameters ÷ the model's."""
        return getattr(self.settings, "lr_scale", 1.0)

    def serves(self, n: int | None) -> bool:
        """Whether this sampler places the distances at ``n`` (None: the trained N); where it
        does not, the model takes `uniform` ones."""
        return self.any_n or n in (None, self.n)

    def sample(
        self,
        rays: Rays,
        n: int | None = None,
        probe: Probe | None = None,
        generator: torch.Generator | None = None,
        train: bool = False,
    ) -> RaySamples:
        """N + 1 distances [n_rays, N+1] along ``rays`` (N: ``n``, None: as trained); ``train``:
        stratified with ``generator`` where the sampler jitters, else deterministic."""
        return uniform_samples(rays, n or self.n)

    def points(self, n: int | None = None) -> int:
        """Distances per ray `sample` returns at ``n`` (None: as trained)."""
        return (n or self.n) + 1

    def evals_per_ray(self, n: int | None = None) -> int:
        """Network evaluations per ray that place the distances at ``n``: the sampler's own
        network and its probe points (one evaluation each)."""
        return 0

    def flops_per_ray(self, n: int | None, probe_flops: float) -> float:
        """Matmul FLOPs per ray that place the distances at ``n``; ``probe_flops``: the
        model's FLOPs of one probe point."""
        return 0.0

    # -- optional hooks (the models call them from theirs; see render/model.py) ---------------
    def prepare_training(self, sample: RaySampleFn) -> None:
        """A fresh run's start: ``sample(n)`` draws n training rays (the same on every rank)."""

    def observe(self, rays: Rays, probe: Probe) -> None:
        """Training, before a batch renders: look at the field along ``rays`` (no autograd)."""

    def narrow(self, rays: Rays, train: bool = False) -> Rays:
        """``rays`` with each [near, far] narrowed to where the sampler sees something (far =
        near: an empty ray, no network call); itself when the sampler narrows nothing. In
        training some rays may keep their interval (exploration)."""
        return rays

    def after_step(self, all_max: AllMax | None = None) -> None:
        """The end of an optimiser step (``all_max``: the maximum over a data-parallel run's
        ranks, in place, so every rank's state stays the same)."""


def uniform_samples(rays: Rays, n: int) -> RaySamples:
    """Equal intervals: N + 1 distances from near to far [n_rays, N+1]."""
    return RaySamples(uniform_posts(rays.near, rays.far, n))


@dataclass(frozen=True)
class SamplerSpec:
    """What the other layers ask of a sampler, in one record (see `registry.register`)."""

    kind: str  # the config's ``sampler.kind``
    config: type  # its settings: a `SamplerConfig` subclass whose ``kind`` default is ``kind``
    build: type  # the `Sampler` subclass: build(settings, the model's N)
    doc: str = ""  # one line for ``--help``

    @property
    def places(self) -> bool:
        return self.build.places

    @property
    def any_n(self) -> bool:
        return self.build.any_n

    def __post_init__(self):
        if not (dataclasses.is_dataclass(self.config) and issubclass(self.config, SamplerConfig)):
            raise TypeError(f"sampler {self.kind!r}: config must be a SamplerConfig dataclass")
        if self.config().kind != self.kind:
            raise TypeError(f"sampler {self.kind!r}: its config's kind default must be that")


def param_groups(model: nn.Module, sampler: Sampler, lr: float) -> list[dict]:
    """Optimiser parameter groups of a model holding ``sampler``: the sampler's parameters at
    ``lr · sampler.lr_scale`` (its posts learn from a weak, noisy signal); one group of all
    parameters, in the model's order, when the scale is 1 or it has none."""
    own = list(sampler.parameters())
    if not own or sampler.lr_scale == 1.0:
        return [{"params": list(model.parameters()), "lr": lr}]
    ids = {id(p) for p in own}
    rest = [p for p in model.parameters() if id(p) not in ids]
    return [{"params": rest, "lr": lr}, {"params": own, "lr": lr * sampler.lr_scale}]
