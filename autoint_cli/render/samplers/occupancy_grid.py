"""The occupancy grid's state and its ray marching (the sampler: `samplers.occupancy`): a binary
grid of the cells where the field has density, kept from the field's own density, and rays
marched at a fixed step through the occupied cells only.

The semantics of nerfacc's ``OccGridEstimator`` (Li et al. 2023), written for this toolkit:

- **grid**: R³ cells of the box ``bounds`` [2, 3] (lower, upper corner). Each cell keeps an
  exponential moving average (EMA) of its *opacity per step*, σ(x)·step at a jittered point x of
  the cell: ``ema ← max(decay·ema, σ(x)·step)``. A cell is occupied where its EMA exceeds
  ``min(mean EMA, threshold)`` (nerfacc's ``occ_thre``; the mean keeps a grid whose field is
  still faint from marking every cell empty). A fresh grid is all occupied.
- **update** every ``every`` optimiser steps: in the first ``warmup`` steps every cell, after
  that a quarter of the cells drawn uniformly plus as many drawn among the occupied ones
  (nerfacc's ``_sample_uniform_and_occupied_cells``), so empty space is re-checked and occupied
  cells are tracked closely. The jitter comes from the caller's generator: ranks of a
  data-parallel run that hold one generator state and one set of weights update alike.
- **marching**: each ray's interval [near, far] is clipped to the box and cut into steps of
  length ``step`` (in world units: step/‖d‖ in t), starting at its entry point; a step is kept
  when the cell of its midpoint is occupied. The kept steps are the ray's *samples*: intervals
  [t_start, t_end] with the field evaluated at the midpoint (nerfacc's ``t_starts``,
  ``t_ends``). A ray that meets no occupied cell gets no sample.
- **early termination**: a ray stops once its transmittance falls below ``stop`` (1e-4); the
  model does it while it evaluates (`samplers.occupancy`).

Vocabulary: ``t_starts``, ``t_ends`` [n_rays, S] padded per ray (``valid`` [n_rays, S] marks
the real samples; padding has zero length, so it composites to nothing).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor, nn

from ...rays import ray_box

MARCH_CHUNK = 1 << 20  # ray × step candidates looked up per pass (memory cap)


class OccupancyGrid(nn.Module):
    """The grid's state (buffers: they travel in checkpoints): the EMA [R³], the binary grid
    [R³], the box [2, 3] and the update count. ``settings``: an `OccupancyConfig`.

    Example::

        >>> from autoint_cli.render.samplers.occupancy import OccupancyConfig
        >>> grid = OccupancyGrid(OccupancyConfig(resolution=4))
        >>> grid.set_bounds(torch.tensor([[-1.0] * 3, [1.0] * 3]))
        >>> grid.update(lambda x: (x.abs().amax(-1) < 0.5).float() * 100, torch.Generator())
        >>> int(grid.occupied.sum())  # the 8 cells around the centre
        8
    """

    def __init__(self, settings):
        super().__init__()
        self.settings = settings
        n = settings.resolution**3
        self.register_buffer("ema", torch.zeros(n))
        self.register_buffer("occupied", torch.ones(n, dtype=torch.bool))
        self.register_buffer("bounds", torch.tensor([[-1.0] * 3, [1.0] * 3]))
        self.register_buffer("updates", torch.zeros((), dtype=torch.int64))
        self.pending: Tensor | None = None  # [R³] this update's opacities, −1: not measured

    @property
    def step(self) -> float:
        """The marching step in world units: the box's diagonal / ``steps``."""
        return float((self.bounds[1] - self.bounds[0]).norm()) / self.settings.steps

    def set_bounds(self, bounds: Tensor) -> None:
        """Set the box [2, 3]; the grid starts all occupied with an empty EMA."""
        self.bounds.copy_(bounds)
        self.ema.zero_()
        self.occupied.fill_(True)

    def cell_of(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Flat cell index [...] of points ``x`` [..., 3] and whether each lies in the box."""
        lo, hi = self.bounds[0], self.bounds[1]
        r = self.settings.resolution
        ijk = torch.floor((x - lo) / (hi - lo) * r).long()
        inside = ((ijk >= 0) & (ijk < r)).all(-1)
        ijk = ijk.clamp(0, r - 1)
        return (ijk[..., 0] * r + ijk[..., 1]) * r + ijk[..., 2], inside

    def cell_points(self, cells: Tensor, generator: torch.Generator) -> Tensor:
        """A uniform random point [k, 3] in each of the flat ``cells`` [k]."""
        r = self.settings.resolution
        ijk = torch.stack([cells // (r * r), (cells // r) % r, cells % r], -1)
        u = torch.rand(ijk.shape, generator=generator, device=generator.device)
        lo, hi = self.bounds[0], self.bounds[1]
        return lo + (ijk.to(lo.dtype) + u.to(lo.device)) / r * (hi - lo)

    def cells_to_update(self, generator: torch.Generator) -> Tensor:
        """The flat cells of this update [k]: all of them in the warm-up, else a quarter of the
        cells uniformly and as many among the occupied ones."""
        n = self.ema.numel()
        if int(self.updates) * self.settings.every < self.settings.warmup:
            return torch.arange(n, device=self.ema.device)
        k = max(n // 4, 1)
        uniform = torch.randint(n, (k,), generator=generator, device=generator.device)
        occupied = self.occupied.nonzero().squeeze(-1)
        if len(occupied):
            pick = torch.randint(len(occupied), (k,), generator=generator, device=generator.device)
            uniform = torch.cat([uniform.to(occupied.device), occupied[pick.to(occupied.device)]])
        return uniform.to(self.ema.device)

    def propose(self, generator: torch.Generator) -> tuple[Tensor, Tensor]:
        """The cells of the next update [k] (`cells_to_update`) and a jittered point in each
        [k, 3], where the caller measures the field's opacity per step."""
        cells = self.cells_to_update(generator)
        return cells, self.cell_points(cells, generator)

    @torch.no_grad()
    def record(self, cells: Tensor, opacity: Tensor) -> None:
        """Keep the opacity per step [k] measured in ``cells`` [k] for `apply_update`."""
        if self.pending is None:
            self.pending = torch.full_like(self.ema, -1.0)
        self.pending.scatter_reduce_(0, cells, opacity.to(self.ema.dtype).clamp_min(0), "amax")

    @torch.no_grad()
    def apply_update(self, all_max: Callable[[Tensor], None] | None = None) -> None:
        """The measured cells' EMA becomes max(decay·EMA, opacity), then the grid is
        thresholded; ``all_max`` maximises the measurements over the ranks of a data-parallel
        run first, in place, so every rank's grid stays the same. Nothing without a
        measurement."""
        if self.pending is None:
            return
        if all_max is not None:
            all_max(self.pending)
        new, self.pending = self.pending, None
        decayed = self.ema * self.settings.decay
        self.ema.copy_(torch.where(new >= 0, torch.maximum(decayed, new), self.ema))
        level = min(float(self.ema.mean()), self.settings.threshold)
        self.occupied.copy_(self.ema > level)
        self.updates += 1

    def update(self, density: Callable[[Tensor], Tensor], generator: torch.Generator) -> None:
        """One whole update from ``density``: points [k, 3] → σ [k] (the opacity per step is
        σ·step)."""
        cells, x = self.propose(generator)
        with torch.no_grad():
            self.record(cells, density(x).reshape(-1) * self.step)
        self.apply_update()

    @torch.no_grad()
    def march(self, rays) -> tuple[Tensor, Tensor, Tensor]:
        """Samples of ``rays`` through the occupied cells (see the module).

        rays: `Rays` with origins, directions [n_rays, 3] and near, far [n_rays]
        Returns t_starts, t_ends, valid: Tensor  # [n_rays, S] — each ray's samples first, in
        order of t, then padding (valid False, t_start = t_end); S is the most any ray has (0
        when no ray meets an occupied cell).

        Example::

            >>> from autoint_cli.render.samplers.occupancy import OccupancyConfig
            >>> grid = OccupancyGrid(OccupancyConfig(resolution=2, steps=4))
            >>> from autoint_cli.rays import Rays
            >>> o, d = torch.tensor([[-3.0, 0, 0]]), torch.tensor([[1.0, 0, 0]])
            >>> rays = Rays(o, d, torch.tensor([0.0]), torch.tensor([9.0]), torch.zeros(1, 6))
            >>> t0, t1, valid = grid.march(rays)  # all occupied: steps of √12/4 from x = −1
            >>> [round(t, 3) for t in t0[valid].tolist()], round(t1[0, -1].item(), 3)
            ([2.0, 2.866, 3.732], 4.0)
        """
        norm = rays.directions.norm(dim=-1).clamp_min(1e-12)
        dt = self.step / norm  # [n_rays] the step in t
        near, far = ray_box(rays.origins, rays.directions, self.bounds, rays.near, rays.far)
        count = torch.where(far > near, torch.ceil((far - near) / dt - 1e-6), 0).long()
        max_count = int(count.max()) if len(count) else 0
        parts = []
        per_pass = max(MARCH_CHUNK // max(max_count, 1), 1)
        for i in range(0, len(count), per_pass):
            sl = slice(i, i + per_pass)
            parts.append(self._march_rows(rays, sl, near[sl], far[sl], dt[sl], count[sl]))
        if not parts:
            empty = near.new_zeros(0, 0)
            return empty, empty, empty.bool()
        width = max(p[0].shape[1] for p in parts)
        padded = [tuple(_pad_columns(x, width) for x in p) for p in parts]
        return tuple(torch.cat([p[j] for p in padded]) for j in range(3))

    def _march_rows(self, rays, sl, near, far, dt, count):
        """`march` for the rays ``sl``: candidates [n, K], kept where occupied, compacted."""
        k = int(count.max()) if len(count) else 0
        j = torch.arange(k, device=near.device, dtype=near.dtype)
        t0 = near[:, None] + j * dt[:, None]  # [n, K]
        t1 = torch.minimum(t0 + dt[:, None], far[:, None])
        mid = 0.5 * (t0 + t1)
        x = rays.origins[sl, None] + mid[..., None] * rays.directions[sl, None]
        cell, inside = self.cell_of(x)
        keep = (j < count[:, None]) & inside & self.occupied[cell]
        return compact(t0, t1, keep)


def compact(t0: Tensor, t1: Tensor, keep: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Each row's kept samples first (in order), then padding; trims the columns to the most
    kept in a row.

    t0, t1: Tensor  # [n_rays, K] sample intervals
    keep: Tensor  # [n_rays, K] bool
    Returns t_starts, t_ends, valid [n_rays, S], S = max kept per row (padding: t_end = t_start).
    """
    order = torch.argsort((~keep).to(torch.int8), dim=1, stable=True)
    s = int(keep.sum(1).max()) if keep.numel() else 0
    order = order[:, :s]
    valid = keep.gather(1, order)
    t0, t1 = t0.gather(1, order), t1.gather(1, order)
    return t0, torch.where(valid, t1, t0), valid


def _pad_columns(x: Tensor, width: int) -> Tensor:
    """``x`` [n, S] padded to [n, width] with its last column (or zeros / False)."""
    if x.shape[1] == width:
        return x
    fill = x[:, -1:] if x.shape[1] else x.new_zeros(len(x), 1)
    if x.dtype == torch.bool:
        fill = torch.zeros_like(fill)
    return torch.cat([x, fill.expand(len(x), width - x.shape[1])], 1)


def occupied_posts(t0: Tensor, t1: Tensor, valid: Tensor, n_sections: int):
    """AutoInt's posts from marched samples: N sections at the quantiles of each ray's occupied
    length, so sections fall only where the grid has density; a ray with no sample gets an
    empty interval.

    t0, t1, valid: Tensor  # [n_rays, S] from `OccupancyGrid.march`
    Returns posts: Tensor  # [n_rays, N+1], increasing, from the first sample's start to the last
    sample's end (all equal where the ray has none), and hit: Tensor  # [n_rays] bool.

    Example::

        >>> t0, t1 = torch.tensor([[0.0, 1, 5]]), torch.tensor([[1.0, 2, 6]])
        >>> occupied_posts(t0, t1, torch.tensor([[True, True, True]]), 2)[0]  # the gap 2…5 is free
        tensor([[0.0000, 1.5000, 6.0000]])
    """
    length = torch.where(valid, t1 - t0, 0)
    cum = torch.cumsum(length, -1)
    total = cum[:, -1:] if cum.shape[1] else t0.new_zeros(len(t0), 1)
    hit = total[:, 0] > 0
    levels = torch.linspace(0, 1, n_sections + 1, dtype=t0.dtype, device=t0.device)
    target = levels * total  # [n_rays, N+1] occupied length before each post
    if cum.shape[1] == 0:
        return t0.new_zeros(len(t0), n_sections + 1), hit
    j = torch.searchsorted(cum.contiguous(), target.contiguous(), right=True)
    j = j.clamp_max(cum.shape[1] - 1)
    before = cum.gather(1, j) - length.gather(1, j)  # occupied length before sample j
    inside = (target - before).clamp_min(0)
    posts = t0.gather(1, j) + torch.minimum(inside, length.gather(1, j))
    first = t0.gather(1, valid.to(torch.int8).argmax(1, keepdim=True))
    posts[:, :1] = first
    posts = torch.cummax(posts, 1).values
    return torch.where(hit[:, None], posts, first.expand_as(posts)), hit
