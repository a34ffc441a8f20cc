"""``sampler.kind: uniform``: equal intervals from near to far, nothing learned.

NeRF's stratified coarse samples with ``jitter``: in training each distance is drawn uniformly
in its bin between the midpoints of the linspace (the first and last bins end at near and far),
as NeRF's ``perturb``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ...rays import Rays
from ..sampling import stratified_samples, uniform_posts
from .base import Probe, RaySamples, Sampler, SamplerConfig


@dataclass
class UniformConfig(SamplerConfig):
    kind: str = "uniform"
    # training: each distance drawn in its bin between the linspace's midpoints (NeRF's
    # perturb; AutoInt draws its own samples inside the sections already)
    jitter: bool = False


def jittered_linspace(
    near, far, n_points: int, generator: torch.Generator | None, jitter: bool
) -> torch.Tensor:
    """``linspace(near, far, n_points)`` [n_rays, n_points]; with ``jitter`` one uniform draw in
    each bin between the midpoints of that linspace (NeRF's coarse samples).

    Example::

        >>> jittered_linspace(torch.tensor([2.0]), torch.tensor([6.0]), 3, None, False)
        tensor([[2., 4., 6.]])
    """
    posts = uniform_posts(near, far, n_points - 1)  # the linspace, exact at near and far
    if not jitter:
        return posts
    mids = 0.5 * (posts[:, 1:] + posts[:, :-1])
    bins = torch.cat([posts[:, :1], mids, posts[:, -1:]], -1)  # [n_rays, n_points+1]
    return stratified_samples(bins, 1, generator, True).squeeze(-1)


class UniformSampler(Sampler):
    """Uniform posts (AutoInt without a sampler), or NeRF's stratified linspace."""

    places = False
    untrained = True

    def sample(
        self,
        rays: Rays,
        n: int | None = None,
        probe: Probe | None = None,
        generator: torch.Generator | None = None,
        train: bool = False,
    ) -> RaySamples:
        """N + 1 equal-interval distances [n_rays, N+1] (jittered in training with ``jitter``)."""
        n = n or self.n
        jitter = train and self.settings.jitter
        return RaySamples(jittered_linspace(rays.near, rays.far, n + 1, generator, jitter))
