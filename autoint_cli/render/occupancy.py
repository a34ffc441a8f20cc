"""Occupancy grid: a binary grid of the cells where the field has density, kept from the
field's own density, and rays marched at a fixed step through the occupied cells only.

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
- **early termination**: a ray stops once its transmittance falls below ``stop`` (1e-4).

Vocabulary: ``t_starts``, ``t_ends`` [n_rays, S] padded per ray (``valid`` [n_rays, S] marks
the real samples; padding has zero length, so it composites to nothing).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ..rays import ray_box
from .compositing import composite, weights_from_optical_depth

MARCH_CHUNK = 1 << 20  # ray × step candidates looked up per pass (memory cap)


@dataclass
class OccupancySettings:
    """The occupancy grid's settings (nerfacc's defaults, scaled by ``steps``)."""

    resolution: int = 64  # R: cells per axis of the box
    steps: int = 256  # marching steps along the box's diagonal (step = diagonal / steps)
    threshold: float = 0.01  # a cell is occupied where its opacity per step exceeds this
    decay: float = 0.95  # the EMA's decay per update
    every: int = 16  # an update every this many optimiser steps
    warmup: int = 256  # the first steps update every cell, later ones a share
    stop: float = 1e-4  # early termination: a ray stops when its transmittance is below this

    def validate(self, key: Callable[[str], Exception]) -> None:
        """Raise ``key(name)`` (the caller's error naming the setting) for a bad value."""
        if self.resolution < 1 or self.resolution > 512:
            raise key("resolution: must be in 1..512")
        if self.steps < 1:
            raise key("steps: must be ≥ 1")
        if not 0 <= self.threshold < 1:
            raise key("threshold: must be in [0, 1)")
        if not 0 <= self.decay <= 1:
            raise key("decay: must be in [0, 1]")
        if self.every < 1 or self.warmup < 0:
            raise key("every: must be ≥ 1" if self.every < 1 else "warmup: must be ≥ 0")
        if not 0 <= self.stop < 1:
            raise key("stop: must be in [0, 1)")


class OccupancyGrid(nn.Module):
    """The grid's state (buffers: they travel in checkpoints): the EMA [R³], the binary grid
    [R³], the box [2, 3] and the update count.

    Example::

        >>> grid = OccupancyGrid(OccupancySettings(resolution=4))
        >>> grid.set_bounds(torch.tensor([[-1.0] * 3, [1.0] * 3]))
        >>> grid.update(lambda x: (x.abs().amax(-1) < 0.5).float() * 100, torch.Generator())
        >>> int(grid.occupied.sum())  # the 8 cells around the centre
        8
    """

    def __init__(self, settings: OccupancySettings):
        super().__init__()
        self.settings = settings
        n = settings.resolution**3
        self.register_buffer("ema", torch.zeros(n))
        self.register_buffer("occupied", torch.ones(n, dtype=torch.bool))
        self.register_buffer("bounds", torch.tensor([[-1.0] * 3, [1.0] * 3]))
        self.register_buffer("updates", torch.zeros((), dtype=torch.int64))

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

    @torch.no_grad()
    def update(self, density: Callable[[Tensor], Tensor], generator: torch.Generator) -> None:
        """One update: ``density`` maps points [k, 3] to σ [k] (≥ 0, the field's own); the
        chosen cells' EMA becomes max(decay·EMA, σ·step), then the grid is thresholded."""
        cells = self.cells_to_update(generator)
        x = self.cell_points(cells, generator)
        opacity = density(x).reshape(-1).to(self.ema.dtype).clamp_min(0) * self.step
        decayed = self.ema[cells] * self.settings.decay
        self.ema.index_put_((cells,), torch.maximum(decayed, opacity))
        level = min(float(self.ema.mean()), self.settings.threshold)
        self.occupied.copy_(self.ema > level)
        self.updates += 1

    @torch.no_grad()
    def march(self, rays) -> tuple[Tensor, Tensor, Tensor]:
        """Samples of ``rays`` through the occupied cells (see the module).

        rays: `Rays` with origins, directions [n_rays, 3] and near, far [n_rays]
        Returns t_starts, t_ends, valid: Tensor  # [n_rays, S] — each ray's samples first, in
        order of t, then padding (valid False, t_start = t_end); S is the most any ray has (0
        when no ray meets an occupied cell).

        Example::

            >>> grid = OccupancyGrid(OccupancySettings(resolution=2, steps=4))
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


def transmittance_before(tau: Tensor) -> Tensor:
    """Light reaching each sample, exp(−Σ_{k<i} τ_k) [n_rays, S], from optical depths τ [n_rays,
    S] (≥ 0)."""
    return torch.exp(-(torch.cumsum(tau, -1) - tau))


def keep_visible(t0: Tensor, t1: Tensor, valid: Tensor, sigma: Tensor, stop: float, norm: Tensor):
    """Early termination: drops the samples after a ray's transmittance fell below ``stop``.

    sigma: Tensor  # [n_rays, S] density at the samples' midpoints (0 at padding)
    norm: Tensor  # [n_rays] ‖d‖, so that τ = σ·(t_end − t_start)·‖d‖
    Returns t_starts, t_ends, valid, compacted as `compact` does.
    """
    tau = sigma.clamp_min(0) * (t1 - t0) * norm[:, None]
    keep = valid & (transmittance_before(tau) >= stop)
    return compact(t0, t1, keep)


def box_diagonal_steps(bounds: Tensor, step: float) -> int:
    """How many steps of length ``step`` cross the box ``bounds`` [2, 3] along its diagonal."""
    return math.ceil(float((bounds[1] - bounds[0]).norm()) / step)


def evaluate_in_groups(
    field: Callable[[Tensor, Tensor], tuple[Tensor, Tensor | None]],
    rays,
    t0: Tensor,
    t1: Tensor,
    valid: Tensor,
    stop: float,
    group: int = 32,
) -> tuple[Tensor, Tensor | None, Tensor, int]:
    """The field at the samples' midpoints, ``group`` samples of each ray at a time, skipping a
    ray once its transmittance is below ``stop`` (early termination).

    field: (x [k, 3], unit view directions [k, 3]) → (σ [k], rgb [k, 3] or None)
    t0, t1, valid: Tensor  # [n_rays, S] from `OccupancyGrid.march`
    Returns σ [n_rays, S] (0 where not evaluated), rgb [n_rays, S, 3] (or None), the mask of
    evaluated samples [n_rays, S] and their count.
    """
    n, s = valid.shape
    norm = rays.directions.norm(dim=-1)
    views = rays.view_directions()
    sigma = t0.new_zeros(n, s)
    rgb = None
    done = torch.zeros_like(valid)
    depth = t0.new_zeros(n)  # optical depth so far
    for c in range(0, s, group):
        cols = slice(c, c + group)
        live = valid[:, cols] & (torch.exp(-depth) >= stop)[:, None]
        rows, j = live.nonzero(as_tuple=True)
        if len(rows):
            j = j + c
            mid = 0.5 * (t0[rows, j] + t1[rows, j])
            x = rays.origins[rows] + mid[:, None] * rays.directions[rows]
            sig, col = field(x, views[rows])
            sigma = sigma.index_put((rows, j), sig.to(sigma.dtype))
            if col is not None:
                if rgb is None:
                    rgb = t0.new_zeros(n, s, 3)
                rgb = rgb.index_put((rows, j), col.to(rgb.dtype))
            done = done.index_put((rows, j), torch.ones_like(rows, dtype=torch.bool))
        tau = sigma[:, cols].clamp_min(0) * (t1[:, cols] - t0[:, cols]) * norm[:, None]
        depth = depth + tau.sum(-1).detach()
    return sigma, rgb, done, int(done.sum())


def composite_samples(sigma, rgb, t0, t1, norm, background):
    """Quadrature over the samples: α_i = 1 − exp(−relu(σ_i)·(t_end − t_start)·‖d‖).

    sigma: Tensor  # [n_rays, S]; rgb: Tensor  # [n_rays, S, 3]; t0, t1 [n_rays, S]
    Returns rgb [n_rays, 3], acc [n_rays], depth [n_rays] (`compositing.composite`).
    """
    tau = torch.relu(sigma) * (t1 - t0) * norm[:, None]
    w, t_end = weights_from_optical_depth(tau)
    return composite(w, rgb, t_end, background, 0.5 * (t0 + t1))


def render_marched(
    grid: OccupancyGrid,
    rays,
    field: Callable[[Tensor, Tensor], tuple[Tensor, Tensor]],
    background,
    density: Callable[[Tensor], Tensor] | None = None,
) -> dict[str, Tensor]:
    """Render ``rays`` by marching the occupancy grid (see the module).

    field: (x [k, 3], unit view directions [k, 3]) → (σ [k], rgb [k, 3]), the model's network
    density: x [k, 3] → σ [k]; when given (training), a pass without gradients finds where each
    ray terminates first, and ``field`` then runs with gradients on the visible samples only
    (nerfacc's ``sigma_fn``); without it the samples are evaluated in groups, stopping each ray
    early, in one pass (rendering).
    Returns rgb [n_rays, 3], acc [n_rays], depth [n_rays] and ``evals_per_ray_actual`` (0-dim:
    network evaluations per ray, the pass without gradients included).
    """
    t0, t1, valid = grid.march(rays)
    norm = rays.directions.norm(dim=-1)
    stop = grid.settings.stop
    extra = 0
    if density is not None:
        with torch.no_grad():
            sigma, _, _, extra = evaluate_in_groups(
                lambda x, _d: (density(x), None), rays, t0, t1, valid, stop
            )
        t0, t1, valid = keep_visible(t0, t1, valid, sigma, stop, norm)
        rows, j = valid.nonzero(as_tuple=True)
        mid = 0.5 * (t0[rows, j] + t1[rows, j])
        x = rays.origins[rows] + mid[:, None] * rays.directions[rows]
        sig, col = field(x, rays.view_directions()[rows])
        sigma = t0.new_zeros(valid.shape).index_put((rows, j), sig)
        rgb = t0.new_zeros(*valid.shape, 3).index_put((rows, j), col)
        count = len(rows)
    else:
        sigma, rgb, done, count = evaluate_in_groups(field, rays, t0, t1, valid, stop)
        if rgb is None:
            rgb = t0.new_zeros(*valid.shape, 3)
        t1 = torch.where(done, t1, t0)  # unevaluated samples: past the ray's end
    out = composite_samples(sigma, rgb, t0, t1, norm, background)
    out["evals_per_ray_actual"] = torch.tensor((count + extra) / max(len(rays), 1))
    return out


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
