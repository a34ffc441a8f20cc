"""Grid posts: sections at the quantiles of a density grid kept up to date by the field's own
integral.

``sampler.kind: grid``. No network of its own and no network evaluation when rendering: the
posts of a ray come from cheap lookups in a coarse 3-D density grid, and the grid learns from
exact integrals of the field it serves.

Vocabulary (per ray, all tensors batched over rays):

- **grid** G [R, R, R]: a density (optical depth per unit length, ≥ 0) per cell of the box
  ``bounds`` [2, 3] (lower and upper corner), which holds the training rays' segments
  (`segment_bounds`). G starts at 0, which gives uniform posts.
- **grid pass** (training): the model's probe (AutoInt: the primal density integral Φσ, no jets,
  no autograd) at the P + 1 uniform posts of a subset of the batch's rays. By the fundamental
  theorem of calculus each of the P bins gets its exact mean density, relu(ΔΦσ_j)/δ_j — a thin
  surface inside a bin is not missed the way a point sample can miss it. Each mean goes to the
  cell of its bin's midpoint.
- **update** after the optimiser step: every cell decays, G ← γ·G (γ: ``sampler.decay``),
  and each cell the pass reached takes the maximum of that and the largest density the pass
  found in it: a running maximum that forgets what the field no longer has.
- **bin weights** along a ray: the grid's density (trilinear) at the midpoints of M equal bins
  of [near, far], τ_j = σ_j·δ_j, w_j = T_j (1 − e^(−τ_j)), T_j = exp(−Σ_{k<j} τ_k).
- **fine posts**: the quantiles of the floored pdf (1 − ε)·w/Σw + ε/M (ε: ``sampler.floor``)
  at levels i/N (rendering) or stratified levels (training), each section widened to at least
  ``sampler.min_width``·(far − near)/N, near and far exactly (`samplers.hierarchical`).

Collapse guard: as for the hierarchical sampler, the pdf is ≥ ε per unit of normalised length,
so one section spans at most `samplers.hierarchical.guard_share` of the ray whatever the grid holds.

Cost: no network evaluation to place the posts (M trilinear lookups per ray); in training the
grid pass adds P + 1 probe evaluations for ``sampler.fraction`` of the batch's rays every
``sampler.every`` steps.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor, nn

from ...config import ConfigValueError
from ...rays import Rays
from ..compositing import weights_from_optical_depth
from ..sampling import posts_from_fractions, uniform_posts
from .base import AllMax, Probe, RaySampleFn, RaySamples, Sampler, SamplerConfig
from .hierarchical import coarse_pdf, posts_at_quantiles, quantile_levels

BOUNDS_RAYS = 65536  # training rays the box is fitted to at a fresh run's start


def segment_bounds(origins: Tensor, directions: Tensor, near: Tensor, far: Tensor) -> Tensor:
    """The box [2, 3] (lower, upper corner) holding every ray segment o + t·d, t ∈ [near, far],
    padded by 1 % of its extent per side; rays with an empty interval (far ≤ near) are left out
    (none at all: the unit cube around the origin)."""
    hit = far > near
    if not bool(hit.any()):
        return torch.tensor([[-1.0] * 3, [1.0] * 3], device=origins.device)
    o, d = origins[hit], directions[hit]
    ends = torch.cat([o + near[hit, None] * d, o + far[hit, None] * d])  # [2·n_hit, 3]
    lo, hi = ends.min(0).values, ends.max(0).values
    pad = 0.01 * (hi - lo).clamp_min(1e-3)
    return torch.stack([lo - pad, hi + pad]).float()


def grid_densities(
    depth: Callable[[Tensor], Tensor], near: Tensor, far: Tensor, n_bins: int
) -> tuple[Tensor, Tensor]:
    """The grid pass along some rays: each bin's mean density from its optical depth.

    depth: t [n_rays, P+1] → τ [n_rays, P], the optical depth of the bins (the model's probe;
    AutoInt: relu(ΔΦσ), exact by the fundamental theorem of calculus)
    near, far: Tensor  # [n_rays]
    Returns the bin midpoints t_mid [n_rays, P] and mean densities τ/δ [n_rays, P] (0 in a
    zero-length bin). No autograd.

    Example::

        t_mid, density = grid_densities(lambda t: probe(rays, t), rays.near, rays.far, 64)
    """
    with torch.no_grad():
        t = uniform_posts(near, far, n_bins)  # [n_rays, P+1]
    tau = depth(t).detach().to(t.dtype)
    with torch.no_grad():
        delta = t.diff(dim=-1)
        density = torch.where(delta > 0, tau / delta.clamp_min(1e-12), 0)
        return (0.5 * (t[:, 1:] + t[:, :-1])).clone(), density.clone()


class DensityGrid(nn.Module):
    """The sampler's state: the grid, its box and the step count (buffers: they travel in
    checkpoints), plus the largest density per cell of this step's grid passes (not saved:
    applied by `apply_update` at the step's end, so every piece of a step reads the same grid).

    resolution: R, cells per axis; decay: γ of the update; samples: M, lookups per ray;
    floor: ε of the pdf; min_width: each section ≥ this fraction of (far − near)/N;
    threshold: clip mode drops bins of smaller optical depth; span_end: the share of a ray's
    grid weight where its visible span ends (`visible_span`)."""

    def __init__(
        self,
        resolution: int,
        decay: float,
        samples: int,
        floor: float,
        min_width,
        mode="quantile",
        threshold: float = 0.0,
        span_end: float = 0.995,
    ):
        super().__init__()
        self.resolution, self.decay, self.samples = resolution, decay, samples
        self.floor, self.min_width = floor, min_width
        self.mode = mode
        self.threshold, self.span_end = threshold, span_end
        self.register_buffer("grid", torch.zeros(resolution, resolution, resolution))
        self.register_buffer("bounds", torch.tensor([[-1.0] * 3, [1.0] * 3]))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))  # bounds set yet
        self.register_buffer("steps", torch.zeros((), dtype=torch.int64))  # updates applied
        self.pending: Tensor | None = None  # [R³] this step's largest pass density, −1: none

    def fit_bounds(self, rays) -> None:
        """Set the box from ``rays`` (`segment_bounds`); the grid starts empty."""
        self.bounds.copy_(segment_bounds(rays.origins, rays.directions, rays.near, rays.far))
        self.grid.zero_()
        self.fitted.fill_(True)

    def cells(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Flat cell index [...] of points ``x`` [..., 3] and whether each lies inside the box."""
        lo, hi = self.bounds[0], self.bounds[1]
        r = self.resolution
        ijk = torch.floor((x - lo) / (hi - lo) * r).long()
        inside = ((ijk >= 0) & (ijk < r)).all(-1)
        ijk = ijk.clamp(0, r - 1)
        return (ijk[..., 0] * r + ijk[..., 1]) * r + ijk[..., 2], inside

    def record(self, rays, t_mid: Tensor, density: Tensor) -> None:
        """Keep a grid pass's densities [n_rays, P] at the points o + t_mid·d for the update."""
        with torch.no_grad():
            x = rays.origins.unsqueeze(1) + t_mid.unsqueeze(-1) * rays.directions.unsqueeze(1)
            idx, inside = self.cells(x)
            if self.pending is None:
                self.pending = torch.full_like(self.grid.reshape(-1), -1.0)
            values = density.to(self.pending.dtype)[inside]
            self.pending.scatter_reduce_(0, idx[inside], values, "amax")

    def apply_update(self, all_max: Callable[[Tensor], None] | None = None) -> None:
        """End of an optimiser step: the cells this step's passes reached take max(γ·G, their
        density) (``all_max`` maximises the pending densities over the ranks of a data-parallel
        run, in place, so every rank updates alike); counts the step."""
        if self.pending is not None:
            if all_max is not None:
                all_max(self.pending)
            new, flat = self.pending, self.grid.view(-1)
            flat.mul_(self.decay)  # every cell forgets: stale densities of the early field fade
            flat.copy_(torch.where(new >= 0, torch.maximum(flat, new), flat))
            self.pending = None
        self.steps += 1

    def lookup(self, x: Tensor) -> Tensor:
        """Trilinear density [...] at points ``x`` [..., 3] (0 outside the box)."""
        lo, hi = self.bounds[0], self.bounds[1]
        u = ((x - lo) / (hi - lo) * 2 - 1).flip(-1)  # grid_sample's (W, H, D) order: (z, y, x)
        shape = x.shape[:-1]
        u = u.reshape(1, -1, 1, 1, 3).to(self.grid.dtype)
        out = nn.functional.grid_sample(
            self.grid[None, None], u, mode="bilinear", padding_mode="zeros", align_corners=False
        )
        return out.reshape(shape).to(x.dtype)

    def carve(self, rays, warmup: int, explore: int = 0):
        """``rays`` with the grid's empty rays emptied (far = near: the background at no cost,
        `render.aabb.render_hits`) once ``warmup`` updates are in: in span mode a ray whose
        grid opacity is < 1 %; in clip mode every ray's interval narrowed to its visible span
        (`visible_span`), empty where the grid sees nothing. The first ``explore`` rays keep
        their interval (training: they find what the grid has not seen yet), as do rays whose
        interval is empty already (box misses: no lookups for them). Otherwise ``rays``
        itself."""
        if self.mode not in ("span", "clip") or int(self.steps) < warmup or explore >= len(rays):
            return rays
        with torch.no_grad():
            ray_index = torch.arange(len(rays), device=rays.near.device)
            todo = ((rays.far > rays.near) & (ray_index >= explore)).nonzero().squeeze(-1)
            sub = rays[todo]
            if self.mode == "clip":
                tau = self._bin_depths(sub)[1]
                tau = torch.where(tau < self.threshold, 0.0, tau)  # haze: free, unseen
                sub_near, sub_far = visible_span(tau, sub.near, sub.far, self.span_end)
            else:
                sub_near = sub.near
                sub_far = torch.where(self.opacity(sub) < 0.01, sub.near, sub.far)
            near = rays.near.index_put((todo,), sub_near)
            far = rays.far.index_put((todo,), sub_far)
        return dataclasses.replace(rays, near=near, far=far)

    def _bin_depths(self, rays) -> tuple[Tensor, Tensor]:
        """The M equal bins of [near, far] [n_rays, M+1] and the grid's optical depth of each
        [n_rays, M] (trilinear density at the bin's midpoint × its length)."""
        t = uniform_posts(rays.near, rays.far, self.samples)  # [n_rays, M+1]
        mid = 0.5 * (t[:, 1:] + t[:, :-1])
        x = rays.origins.unsqueeze(1) + mid.unsqueeze(-1) * rays.directions.unsqueeze(1)
        return t, self.lookup(x) * t.diff(dim=-1)

    def opacity(self, rays) -> Tensor:
        """The grid's opacity along each ray, 1 − exp(−Σ τ) [n_rays]."""
        return -torch.expm1(-self._bin_depths(rays)[1].sum(-1))

    def posts(
        self,
        rays,
        n_sections: int,
        generator: torch.Generator | None = None,
        jitter: bool = False,
    ) -> Tensor:
        """Posts [n_rays, N+1] along ``rays`` (see the module): clip mode N equal sections of
        the interval (`carve` narrowed it), span mode `span_posts`, quantile mode the quantiles
        of the grid's floored bin weights; no autograd (a stop-gradient input of the render)."""
        with torch.no_grad():
            if self.mode == "clip":  # the interval is the span already (`carve`)
                return uniform_posts(rays.near, rays.far, n_sections)
            t, tau = self._bin_depths(rays)
            if self.mode == "span" and n_sections >= 3:
                end = self.span_end
                return span_posts(tau, rays.near, rays.far, n_sections, self.min_width, end)
            pdf = coarse_pdf(tau, self.floor)
            levels = quantile_levels(len(t), n_sections, generator, jitter, t.dtype, t.device)
            return posts_at_quantiles(pdf, rays.near, rays.far, levels, self.min_width)


def visible_span(
    tau: Tensor, near: Tensor, far: Tensor, end: float = 0.995
) -> tuple[Tensor, Tensor]:
    """The grid's visible span of each ray: from the bin where its weights reach 0.5 % of their
    sum to the bin where they reach ``end`` (99.5 %), one bin wider each side; far = near
    (empty) where the grid's opacity is < 1 %.

    tau: Tensor  # [n_rays, M] the grid's optical depth of M equal bins of [near, far]
    Returns near, far [n_rays].
    """
    lo, hi, total = _span_fractions(tau, end)
    length = far - near
    start, stop = near + lo * length, near + hi * length
    return start, torch.where(total[:, 0] < 0.01, start, stop)


def _span_fractions(tau: Tensor, end: float) -> tuple[Tensor, Tensor, Tensor]:
    """Start and end of the visible span as fractions of [near, far] [n_rays], and the sum of
    the grid's weights [n_rays, 1] (its opacity)."""
    m = tau.shape[-1]
    w, _ = weights_from_optical_depth(tau)
    total = w.sum(-1, keepdim=True)
    cdf = torch.cumsum(w, -1) / total.clamp_min(1e-30)
    levels = torch.tensor([0.005, end], dtype=cdf.dtype, device=cdf.device).expand(len(w), 2)
    j = torch.searchsorted(cdf.contiguous(), levels.contiguous()).clamp_max(m - 1)
    lo = (j[:, 0] - 1).clamp_min(0).to(tau.dtype) / m
    hi = (j[:, 1] + 2).clamp_max(m).to(tau.dtype) / m
    return lo, hi, total


def span_posts(
    tau: Tensor, near: Tensor, far: Tensor, n_sections: int, min_width: float, end: float = 0.995
) -> Tensor:
    """Posts [n_rays, N+1]: one section before the grid's visible span, N − 2 equal sections
    across it, one after it. The span runs from the bin where the grid's weights reach 0.5 %
    of their sum to the bin where they reach ``end`` (99.5 %), one bin wider each side; a ray
    whose grid opacity is < 1 % gets uniform posts.

    tau: Tensor  # [n_rays, M] the grid's optical depth of M equal bins of [near, far]
    """
    lo, hi, total = _span_fractions(tau, end)
    inner = torch.linspace(0, 1, n_sections - 1, dtype=tau.dtype, device=tau.device)
    q = lo[:, None] + (hi - lo)[:, None] * inner  # [n_rays, N−1] the span's posts
    uniform = torch.arange(1, n_sections, dtype=tau.dtype, device=tau.device) / n_sections
    q = torch.where(total < 0.01, uniform, q)  # nothing to follow
    zero, one = q.new_zeros(len(q), 1), q.new_ones(len(q), 1)
    frac = torch.diff(torch.cat([zero, q, one], -1), dim=-1).clamp_min(0.0)
    frac = frac / frac.sum(-1, keepdim=True)
    return posts_from_fractions(frac, near, far, min_width)


@dataclass
class GridConfig(SamplerConfig):
    kind: str = "grid"
    resolution: int = 32  # R cells per axis of the training rays' box
    fraction: float = 0.0625  # share of each batch's rays in the grid pass
    bins: int = 64  # P bins of a grid-pass ray (P + 1 probe evaluations)
    every: int = 1  # a grid pass every this many steps
    decay: float = 0.98  # γ: each pass G ← γ·G, then max with what it found
    samples: int = 64  # M lookups per ray that place the posts
    # clip (each ray's interval narrowed to the grid's visible span, N equal sections across
    # it), span (a section before and after that span, N − 2 equal sections across it) or
    # quantile (posts at the quantiles of the grid's weights)
    posts: Literal["clip", "span", "quantile"] = "clip"
    threshold: float = 0.01  # clip posts: grid bins of optical depth < this count as empty
    # clip/span posts: the visible span ends where the grid's weights along the ray reach this
    # share of their sum (lower: the sections end closer behind the surface)
    span_end: float = 0.995
    # clip/span posts: share of each batch's rays trained over their whole interval (uniform
    # posts in clip mode), so surfaces the grid has not seen are still found (lego without
    # the box, one seed: 17.20 dB without, 17.79 with)
    explore: float = 0.0625
    warmup: int = 100  # clip/span posts: steps before the grid may carve rays
    jitter: bool = True  # stratified quantile levels in training (else i/N)
    floor: float = 0.1  # ε of the pdf's uniform floor (the collapse guard)
    min_width: float = 0.05  # each section ≥ this fraction of (far − near)/N

    def validate(self) -> None:
        if not 2 <= self.resolution <= 256:
            raise ConfigValueError("resolution", "must be in 2..256")
        if not 0.0 < self.fraction <= 1.0:
            raise ConfigValueError("fraction", "must be in (0, 1]")
        for key in ("bins", "samples"):
            if not 1 <= getattr(self, key) <= 1024:
                raise ConfigValueError(key, "must be in 1..1024")
        if self.every < 1:
            raise ConfigValueError("every", "must be ≥ 1")
        if not 0.0 <= self.decay <= 1.0:
            raise ConfigValueError("decay", "must be in [0, 1]")
        if not 0.0 <= self.explore <= 1.0:
            raise ConfigValueError("explore", "must be in [0, 1]")
        if not 0.0 <= self.threshold < 1.0:
            raise ConfigValueError("threshold", "must be in [0, 1)")
        if not 0.0 < self.floor <= 1.0:
            raise ConfigValueError("floor", "must be in (0, 1]")
        if not 0.5 <= self.span_end <= 1.0:
            raise ConfigValueError("span_end", "must be in [0.5, 1]")
        if not 0.0 <= self.min_width < 1.0:
            raise ConfigValueError("min_width", "must be in [0, 1)")


class GridSampler(Sampler):
    """Posts from a density grid the probe keeps up to date (see the module); its state, the
    `DensityGrid` ``density``, travels in the checkpoint.

    Example::

        sampler = GridSampler(GridConfig(resolution=16), n=8)
        sampler.prepare_training(lambda n: rays[:n])  # the box
        sampler.observe(rays, probe)  # training, each batch: the grid pass
        sampler.after_step()  # the step's update
        sampler.sample(sampler.narrow(rays), 8).t  # [n_rays, 9]
    """

    def __init__(self, settings: GridConfig, n: int):
        super().__init__(settings, n)
        s = settings
        self.density = DensityGrid(
            s.resolution, s.decay, s.samples, s.floor, s.min_width, s.posts, s.threshold, s.span_end
        )

    def sample(
        self,
        rays: Rays,
        n: int | None = None,
        probe: Probe | None = None,
        generator: torch.Generator | None = None,
        train: bool = False,
    ) -> RaySamples:
        """Posts [n_rays, N+1] from grid lookups (no network evaluation)."""
        jitter = train and self.settings.jitter
        return RaySamples(self.density.posts(rays, n or self.n, generator, jitter))

    def prepare_training(self, sample: RaySampleFn) -> None:
        """The box from `BOUNDS_RAYS` training rays."""
        self.density.fit_bounds(sample(BOUNDS_RAYS))

    def observe(self, rays: Rays, probe: Probe) -> None:
        """The grid pass: the bin densities of the probe along the first ``fraction`` of
        ``rays`` (those with a non-empty interval) every ``every`` steps."""
        grid, s = self.density, self.settings
        if not bool(grid.fitted):  # a model trained outside the trainer: this batch's box
            grid.fit_bounds(rays)
        if int(grid.steps) % s.every:
            return
        sub = rays[: max(1, math.ceil(s.fraction * len(rays)))]
        sub = sub[(sub.far > sub.near).nonzero().squeeze(-1)]
        if len(sub):
            grid.record(sub, *grid_densities(lambda t: probe(sub, t), sub.near, sub.far, s.bins))

    def narrow(self, rays: Rays, train: bool = False) -> Rays:
        """Clip/span posts: the grid's empty rays emptied once ``warmup`` updates are in (in
        training the first ``explore`` share keeps its interval)."""
        explore = math.ceil(self.settings.explore * len(rays)) if train else 0
        return self.density.carve(rays, self.settings.warmup, explore)

    def after_step(self, all_max: AllMax | None = None) -> None:
        self.density.apply_update(all_max)
