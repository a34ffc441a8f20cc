"""Hierarchical posts: sections placed at the quantiles of the field's own density integral.

``sampler.kind: hierarchical``. No network of its own: the posts of a ray come from a cheap
look at the field it renders.

Vocabulary (per ray, all tensors batched over rays):

- **coarse pass**: the model's probe (AutoInt: the primal density integral Φσ, no jets, no
  autograd) at the N_c + 1 uniform posts of [near, far] (``sampler.coarse`` = N_c).
- **bin weights** w_j = T_j (1 − e^(−τ_j)) of the N_c coarse bins, τ_j their optical depth as the
  integral render computes it (relu: max(ΔΦσ_j, 0)), T_j = exp(−Σ_{k<j} τ_k).
- **pdf** p_j = (1 − ε) w_j / Σw + ε / N_c, piecewise constant over the coarse bins (ε:
  ``sampler.floor``; a ray with Σw = 0 gets the uniform pdf).
- **quantile levels** u_0 = 0 < u_1 < … < u_N = 1: u_i = i/N when rendering, u_i = (i − ½ + ξ_i)/N
  with ξ_i ~ U[0, 1) in training (stratified jitter; still strictly increasing).
- **fine posts**: the inverse CDF of the pdf at the u_i, then every section widened to at least
  ``sampler.min_width`` · (far − near)/N (`posts_from_fractions`); near and far exactly.

Collapse guard: the pdf is ≥ ε per unit of normalised length, so a section holding pdf mass Δu
spans at most Δu/ε of [near, far]. With Δu = 1/N (rendering) a section's share of the ray is at
most ``guard_share(N, ε, min_width)`` = min_width/N + (1 − min_width)/(N·ε) — at ε = 0.1 ten
uniform widths —, whatever the field has learned; with the training jitter Δu ≤ 2/N (twice that).

Cost: N_c + 1 probe evaluations per ray (AutoInt: the density network's primal pass; the
shared-trunk network computes colour as well: it is one network), on top of the model's
evaluations at the fine posts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from ...config import ConfigValueError
from ...rays import Rays
from ..compositing import safe_divide, weights_from_optical_depth
from ..sampling import posts_from_fractions, uniform_posts
from .base import Probe, RaySamples, Sampler, SamplerConfig


@dataclass
class HierarchicalConfig(SamplerConfig):
    kind: str = "hierarchical"
    coarse: int = 16  # N_c coarse bins (N_c + 1 probe evaluations per ray)
    floor: float = 0.1  # ε of the pdf's uniform floor (the collapse guard)
    min_width: float = 0.05  # each section ≥ this fraction of (far − near)/N

    def validate(self) -> None:
        if not 1 <= self.coarse <= 1024:
            raise ConfigValueError("coarse", "must be in 1..1024")
        if not 0.0 < self.floor <= 1.0:
            raise ConfigValueError("floor", "must be in (0, 1]")
        if not 0.0 <= self.min_width < 1.0:
            raise ConfigValueError("min_width", "must be in [0, 1)")


def optical_depth(phi_sigma: Tensor, posts: Tensor, activation: str = "relu") -> Tensor:
    """Optical depth of each section from Φσ at its posts, as the integral render takes it.

    phi_sigma, posts: Tensor  # [n_rays, P+1]
    Returns τ [n_rays, P]: relu(ΔΦσ) (``activation`` relu), else softplus(ΔΦσ/δ)·δ.
    """
    dphi = phi_sigma.diff(dim=-1)
    if activation == "relu":
        return torch.relu(dphi)
    delta = posts.diff(dim=-1)
    return torch.nn.functional.softplus(safe_divide(dphi, delta)) * delta


def coarse_pdf(tau: Tensor, floor: float) -> Tensor:
    """The floored pdf over the coarse bins from their optical depths.

    tau: Tensor  # [n_rays, N_c], ≥ 0
    Returns p [n_rays, N_c] = (1 − floor)·w/Σw + floor/N_c, w = T(1 − e^(−τ)); summing to 1.
    """
    w, _ = weights_from_optical_depth(tau)
    total = w.sum(-1, keepdim=True)
    n_c = tau.shape[-1]
    # an empty ray (Σw = 0) has nothing to follow: uniform
    shape = torch.where(total > 0, w / total.clamp_min(1e-30), torch.full_like(w, 1.0 / n_c))
    return (1.0 - floor) * shape + floor / n_c


def quantile_levels(
    n_rays: int,
    n_sections: int,
    generator: torch.Generator | None = None,
    jitter: bool = False,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str = "cpu",
) -> Tensor:
    """The interior levels u_1 … u_{N−1} [n_rays, N−1]: i/N, or (i − ½ + ξ)/N with ``jitter``."""
    i = torch.arange(1, n_sections, device=device, dtype=dtype)
    if not jitter:
        return (i / n_sections).expand(n_rays, -1).contiguous()
    dev = generator.device if generator is not None else device
    xi = torch.rand((n_rays, n_sections - 1), generator=generator, dtype=dtype, device=dev)
    return (i - 0.5 + xi.to(device)) / n_sections


def posts_at_quantiles(
    pdf: Tensor, near: Tensor, far: Tensor, levels: Tensor, min_width: float
) -> Tensor:
    """Posts at the quantile ``levels`` of a piecewise-constant pdf over equal bins of [near, far].

    pdf: Tensor  # [n_rays, M], > 0, summing to 1
    near, far: Tensor  # [n_rays]
    levels: Tensor  # [n_rays, N−1], increasing in (0, 1)
    Returns posts [n_rays, N+1], monotone, posts[:, 0] = near and posts[:, -1] = far exactly,
    every section ≥ ``min_width``·(far − near)/N.
    """
    m = pdf.shape[-1]
    cdf = torch.cumsum(pdf, -1)  # [n_rays, M]: the CDF at the right edge of each bin
    # the bin holding each level (clamped: rounding can leave cdf[:, -1] just below 1)
    j = torch.searchsorted(cdf, levels).clamp_max(m - 1)
    mass = torch.gather(pdf, -1, j)
    below = torch.gather(cdf, -1, j) - mass  # the CDF at the bin's left edge
    inside = ((levels - below) / mass.clamp_min(1e-12)).clamp(0.0, 1.0)
    q = (j.to(pdf.dtype) + inside) / m  # [n_rays, N−1] in [0, 1]
    zero, one = q.new_zeros(q.shape[0], 1), q.new_ones(q.shape[0], 1)
    frac = torch.diff(torch.cat([zero, q, one], -1), dim=-1).clamp_min(0.0)  # [n_rays, N]
    frac = frac / frac.sum(-1, keepdim=True)
    return posts_from_fractions(frac, near, far, min_width)


def hierarchical_posts(
    depth: Callable[[Tensor], Tensor],
    near: Tensor,
    far: Tensor,
    n_sections: int,
    n_coarse: int,
    floor: float,
    min_width: float,
    generator: torch.Generator | None = None,
    jitter: bool = False,
) -> Tensor:
    """Fine posts [n_rays, N+1] at the quantiles of the coarse pass's floored pdf.

    depth: t [n_rays, N_c+1] → τ [n_rays, N_c], the optical depth of the coarse bins (the
    model's probe along these rays; called with autograd as it is, its result detached).
    The posts are a stop-gradient input of the render (the field learns nothing from where its
    posts fall; a ``requires_grad`` False tensor comes back).

    Example::

        posts = hierarchical_posts(lambda t: probe(rays, t), rays.near, rays.far, 8, 16, 0.1, 0.05)
    """
    with torch.no_grad():
        coarse = uniform_posts(near, far, n_coarse)  # [n_rays, N_c+1]
    tau = depth(coarse).detach().to(coarse.dtype)
    with torch.no_grad():
        pdf = coarse_pdf(tau, floor)
        levels = quantile_levels(
            len(near), n_sections, generator, jitter, coarse.dtype, coarse.device
        )
        # clone: a normal tensor even where τ came from an inference-mode pass
        return posts_at_quantiles(pdf, near, far, levels, min_width).clone()


class HierarchicalSampler(Sampler):
    """Posts at the quantiles of the probe's coarse pass (see the module)."""

    probes = True
    untrained = True

    def sample(
        self,
        rays: Rays,
        n: int | None = None,
        probe: Probe | None = None,
        generator: torch.Generator | None = None,
        train: bool = False,
    ) -> RaySamples:
        """Fine posts [n_rays, N+1]; ``train``: stratified quantile levels from ``generator``."""
        if probe is None:
            raise ValueError("the hierarchical sampler needs the model's probe")
        s = self.settings
        posts = hierarchical_posts(
            lambda t: probe(rays, t),
            rays.near,
            rays.far,
            n or self.n,
            s.coarse,
            s.floor,
            s.min_width,
            generator,
            train,
        )
        return RaySamples(posts)

    def evals_per_ray(self, n: int | None = None) -> int:
        return self.settings.coarse + 1  # the coarse pass

    def flops_per_ray(self, n: int | None, probe_flops: float) -> float:
        return (self.settings.coarse + 1) * probe_flops


def guard_share(n_sections: int, floor: float, min_width: float, jitter: bool = False) -> float:
    """The most of [near, far] one fine section can span (see the module's collapse guard)."""
    mass = (2.0 if jitter else 1.0) / n_sections
    return min(1.0, min_width / n_sections + (1.0 - min_width) * mass / floor)
