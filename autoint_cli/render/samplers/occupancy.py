"""``sampler.kind: occupancy``: an occupancy grid kept from the field's own density, and rays
marched at a fixed step through its occupied cells only (nerfacc's ``OccGridEstimator``).

The grid and the marching are `occupancy_grid`. This module makes them a sampler for both
models:

- ``points: march`` (NeRF's reading, nerfacc's recipe; ``auto``, the default, for NeRF): the
  points are the midpoints of every marching step between the ray's first and last occupied
  step, ``valid`` where the step's cell is occupied; the model evaluates the valid points only
  and stops a ray once its transmittance is below ``stop`` (`RaySamples.stop`). One network
  instead of coarse + fine.
- ``points: sections`` (AutoInt's reading; ``auto`` for AutoInt): N sections at the quantiles
  of each ray's occupied length (`occupancy_grid.occupied_posts`), so every post lies where the
  grid has density.

Either way a ray that meets no occupied cell is emptied (`narrow`: far = near) and costs no
network evaluation. In training, every ``every`` steps the model's probe measures the opacity
per step, τ over one step, at a jittered point of each chosen cell (in a direction and with the
view code of a random ray of the batch); after the optimiser step the measurements, maximised
over the ranks of a data-parallel run, update the grid's EMA. The jitter comes from a generator
seeded by the update count, so ranks and resumed runs update alike.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import torch

from ...config import ConfigValueError
from ...rays import Rays
from .base import AllMax, Probe, RaySampleFn, RaySamples, Sampler, SamplerConfig
from .grid import BOUNDS_RAYS, segment_bounds
from .occupancy_grid import OccupancyGrid, occupied_posts

PROBE_RAYS = 1 << 16  # cell measurements per probe call (memory cap)
SEED = 0x0CC  # the update generator's seed: SEED + the update count


@dataclass
class OccupancyConfig(SamplerConfig):
    kind: str = "occupancy"
    # march: every occupied step is a point (nerfacc); sections: N sections across the occupied
    # length; auto: march for NeRF, sections for AutoInt
    points: Literal["auto", "march", "sections"] = "auto"
    resolution: int = 32  # R: cells per axis of the training rays' box
    steps: int = 128  # marching steps along the box's diagonal (the step: diagonal / steps)
    threshold: float = 0.01  # a cell is occupied where its opacity per step exceeds this
    decay: float = 0.95  # the EMA's decay per update
    every: int = 16  # an update every this many optimiser steps
    warmup: int = 256  # the first steps update every cell, later ones a share
    stop: float = 1.0e-4  # march: a ray stops when its transmittance is below this

    def validate(self) -> None:
        if not 1 <= self.resolution <= 256:
            raise ConfigValueError("resolution", "must be in 1..256")
        if not 1 <= self.steps <= 4096:
            raise ConfigValueError("steps", "must be in 1..4096")
        if not 0 <= self.threshold < 1:
            raise ConfigValueError("threshold", "must be in [0, 1)")
        if not 0 <= self.decay <= 1:
            raise ConfigValueError("decay", "must be in [0, 1]")
        if self.every < 1:
            raise ConfigValueError("every", "must be ≥ 1")
        if self.warmup < 0:
            raise ConfigValueError("warmup", "must be ≥ 0")
        if not 0 <= self.stop < 1:
            raise ConfigValueError("stop", "must be in [0, 1)")


class OccupancySampler(Sampler):
    """Points or posts through the occupied cells (see the module).

    Example::

        sampler = OccupancySampler(OccupancyConfig(), n=63)
        sampler.prepare_training(draw_rays)       # the box from the training rays
        rays = sampler.narrow(rays)               # empty where no occupied cell is met
        sampler.sample(rays).t.shape              # [n_rays, at most steps + 1]
    """

    def __init__(self, settings: OccupancyConfig, n: int):
        super().__init__(settings, n)
        self.grid = OccupancyGrid(settings)
        self.register_buffer("seen", torch.zeros((), dtype=torch.int64))  # optimiser steps
        self.measuring = False  # this step measures (`observe`), applied in `after_step`

    @property
    def march(self) -> bool:
        """Whether the points are the marched steps (else N sections across them)."""
        points = self.settings.points
        return points == "march" or (points == "auto" and self.reads == "points")

    def points(self, n: int | None = None) -> int:
        """At most ``steps`` + 1 points (march; the steps of the box's diagonal), else N + 1."""
        return self.settings.steps + 1 if self.march else (n or self.n) + 1

    def narrow(self, rays: Rays, train: bool = False) -> Rays:
        """Each ray's interval narrowed to its first to last occupied step; empty (far = near)
        where it meets no occupied cell or misses the grid's box."""
        with torch.no_grad():
            t0, t1, valid = self.grid.march(rays)
            if valid.shape[1] == 0:
                return dataclasses.replace(rays, far=rays.near.clone())
            first = t0.gather(1, valid.to(torch.int8).argmax(1, keepdim=True))[:, 0]
            last = torch.where(valid, t1, t0.new_full((), -torch.inf)).amax(1)
            hit = valid.any(1)
            near = torch.where(hit, first, rays.near)
            far = torch.where(hit, last, rays.near)
        return dataclasses.replace(rays, near=near, far=far)

    def sample(
        self,
        rays: Rays,
        n: int | None = None,
        probe: Probe | None = None,
        generator: torch.Generator | None = None,
        train: bool = False,
    ) -> RaySamples:
        """march: the steps' midpoints [n_rays, S+1] with ``valid`` where occupied (S: the most
        steps of a ray; each ray's last point closes its last step); sections: N + 1 posts
        across the occupied length. Deterministic (the grid places, nothing is drawn)."""
        with torch.no_grad():
            if not self.march:
                t0, t1, valid = self.grid.march(rays)
                return RaySamples(occupied_posts(t0, t1, valid, n or self.n)[0])
            return self._steps(rays)

    def _steps(self, rays: Rays) -> RaySamples:
        dt = self.grid.step / rays.directions.norm(dim=-1).clamp_min(1e-12)  # [n_rays]
        count = torch.ceil((rays.far - rays.near) / dt - 1e-6).clamp_min(0).long()
        s = int(count.max()) if len(count) else 0
        j = torch.arange(s + 1, device=dt.device)
        i = torch.minimum(j, count[:, None]).to(dt.dtype)  # padding repeats the closing point
        t = rays.near[:, None] + (i + 0.5) * dt[:, None]  # [n_rays, S+1]
        x = rays.origins[:, None] + t[..., None] * rays.directions[:, None]
        cell, inside = self.grid.cell_of(x)
        valid = (j < count[:, None]) & inside & self.grid.occupied[cell]
        return RaySamples(t, valid, stop=self.settings.stop)

    # -- training hooks --------------------------------------------------------------------
    def prepare_training(self, sample: RaySampleFn) -> None:
        """A fresh run: the box of the training rays' segments; the grid starts all occupied."""
        rays = sample(BOUNDS_RAYS)
        self.grid.set_bounds(segment_bounds(rays.origins, rays.directions, rays.near, rays.far))

    def observe(self, rays: Rays, probe: Probe) -> None:
        """Every ``every``-th step: the probe's opacity per step at a jittered point of each
        chosen cell, kept for `after_step`."""
        if int(self.seen) % self.settings.every or len(rays) == 0:
            return
        gen = torch.Generator().manual_seed(SEED + int(self.grid.updates))
        cells, x = self.grid.propose(gen)
        pick = torch.randint(len(rays), (len(cells),), generator=gen).to(x.device)
        with torch.no_grad():
            for i in range(0, len(cells), PROBE_RAYS):
                sl = slice(i, i + PROBE_RAYS)
                self.grid.record(cells[sl], self._opacity(rays[pick[sl]], x[sl], probe))
        self.measuring = True

    def _opacity(self, rays: Rays, x: torch.Tensor, probe: Probe) -> torch.Tensor:
        """τ [k] over one marching step centred on the points ``x`` [k, 3], along ``rays``'
        directions (with their view codes)."""
        d = rays.directions
        dt = self.grid.step / d.norm(dim=-1).clamp_min(1e-12)
        seg = dataclasses.replace(
            rays, origins=x - 0.5 * dt[:, None] * d, near=torch.zeros_like(dt), far=dt
        )
        t = torch.stack([torch.zeros_like(dt), dt], -1)  # [k, 2]: one interval
        return probe(seg, t)[:, 0]

    def after_step(self, all_max: AllMax | None = None) -> None:
        if self.measuring:
            self.grid.apply_update(all_max)
            self.measuring = False
        self.seen += 1
