"""NeRF's hierarchical sampling, ``sampler.kind: coarse-fine`` (Mildenhall et al. 2020).

The N + 1 coarse points of `uniform` (``linspace(near, far)``, stratified in training as NeRF's
``perturb``), then ``fine`` inverse-CDF importance samples from the probe's weights at those
points (NeRF's ``sample_pdf``), all of them returned sorted: N + 1 + fine distances per ray. The
probe is the model's coarse pass (NeRF: its coarse network, whose render enters the loss); with
``fine: 0`` there is no probe and the coarse points are the samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ...config import ConfigValueError
from ...rays import Rays
from ..compositing import weights_from_optical_depth
from .base import Probe, RaySamples, Sampler, SamplerConfig
from .uniform import jittered_linspace


@dataclass
class CoarseFineConfig(SamplerConfig):
    kind: str = "coarse-fine"
    fine: int = 128  # importance samples per ray added to the N + 1 coarse points (0: none)
    jitter: bool = True  # training: stratified coarse points and random fine quantiles

    def validate(self) -> None:
        if not 0 <= self.fine <= 4096:
            raise ConfigValueError("fine", "must be in 0..4096")


def sample_pdf(
    bins: Tensor,
    weights: Tensor,
    n_samples: int,
    deterministic: bool = False,
    generator: torch.Generator | None = None,
    eps: float = 1e-5,
) -> Tensor:
    """Inverse-CDF samples of the piecewise-constant density ``weights`` on ``bins`` (NeRF's
    ``sample_pdf``).

    bins: Tensor  # [n_rays, M+1] increasing bin edges
    weights: Tensor  # [n_rays, M] ≥ 0 (``eps`` is added, so all-zero weights sample uniformly)
    A sample that lands on a zero-width CDF step (denominator < 1e-5, NeRF's guard) takes the
    lower bin edge.
    Returns t: Tensor  # [n_rays, n_samples], sorted when ``deterministic`` (u = linspace(0, 1)),
    else from u ~ U[0, 1). Not differentiable (NeRF detaches the fine samples).

    Example::

        >>> sample_pdf(torch.tensor([[0.0, 1, 3]]), torch.tensor([[1.0, 3]]), 1, True, eps=0)
        tensor([[0.]])
    """
    weights = weights.detach() + eps
    pdf = weights / weights.sum(-1, keepdim=True)
    cdf = torch.cat([torch.zeros_like(pdf[..., :1]), torch.cumsum(pdf, -1)], -1)  # [n, M+1]
    shape = (*cdf.shape[:-1], n_samples)
    if deterministic:
        u = torch.linspace(0.0, 1.0, n_samples, dtype=cdf.dtype, device=cdf.device).expand(shape)
    else:
        dev = generator.device if generator is not None else cdf.device
        u = torch.rand(shape, generator=generator, dtype=cdf.dtype, device=dev).to(cdf.device)
    u = u.contiguous()
    idx = torch.searchsorted(cdf.contiguous(), u, right=True)
    below = (idx - 1).clamp(0, cdf.shape[-1] - 1)
    above = idx.clamp(0, cdf.shape[-1] - 1)
    c0, c1 = cdf.gather(-1, below), cdf.gather(-1, above)
    b0, b1 = bins.detach().gather(-1, below), bins.detach().gather(-1, above)
    denom = c1 - c0
    frac = (u - c0) / torch.where(denom < 1e-5, torch.ones_like(denom), denom)
    return b0 + frac * (b1 - b0)


class CoarseFineSampler(Sampler):
    """NeRF's coarse points plus importance samples from the probe (see the module).

    Example::

        sampler = CoarseFineSampler(CoarseFineConfig(fine=128), n=63)
        sampler.sample(rays, probe=probe).t.shape  # [n_rays, 192]
    """

    @property
    def probes(self) -> bool:
        return self.settings.fine > 0

    def sample(
        self,
        rays: Rays,
        n: int | None = None,
        probe: Probe | None = None,
        generator: torch.Generator | None = None,
        train: bool = False,
    ) -> RaySamples:
        """N + 1 coarse and ``fine`` importance distances, sorted [n_rays, N+1+fine]."""
        n = n or self.n
        jitter = train and self.settings.jitter
        t_c = jittered_linspace(rays.near, rays.far, n + 1, generator, jitter)
        if not self.probes:
            return RaySamples(t_c)
        if probe is None:
            raise ValueError("the coarse-fine sampler needs the model's probe")
        w, _ = weights_from_optical_depth(probe(rays, t_c).detach())  # [n_rays, N]
        mids = 0.5 * (t_c[:, 1:] + t_c[:, :-1])  # NeRF's bins: between the coarse points
        t_f = sample_pdf(mids, w[:, 1:], self.settings.fine, not jitter, generator)
        return RaySamples(torch.sort(torch.cat([t_c, t_f], -1), -1).values)

    def points(self, n: int | None = None) -> int:
        return (n or self.n) + 1 + self.settings.fine

    def evals_per_ray(self, n: int | None = None) -> int:
        return (n or self.n) + 1 if self.probes else 0  # the coarse pass

    def flops_per_ray(self, n: int | None, probe_flops: float) -> float:
        return self.evals_per_ray(n) * probe_flops
