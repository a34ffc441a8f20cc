"""The paper's sampling network (supplement §3), ``sampler.kind: paper``, and its N-agnostic
variant, ``sampler.kind: quantile``.

The network predicts the posts of each ray from its encoded origin and direction; it runs once
per ray and learns only through the rendering loss (gradients reach it through the sample
positions and the section lengths). ``paper``: N section fractions (a softmax, so the posts are
monotone by construction), for its trained N only. ``quantile``: a density over M equal bins of
[near, far] whose quantiles give the posts at any N (`quantile_posts`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ...budget import mlp_params, require_float32, require_model_fits
from ...config import ConfigValueError
from ...rays import Rays
from ..model import linear_flops
from ..sampling import encode, posts_from_fractions
from .base import Probe, RaySamples, Sampler, SamplerConfig

BANDS = 5  # PE bands on the ray's origin and direction (66 features)


@dataclass
class PaperConfig(SamplerConfig):
    kind: str = "paper"
    width: int = 256  # hidden width of the sampling network
    layers: int = 6  # Linear layers of the sampling network
    min_width: float = 0.05  # each section ≥ this fraction of (far − near)/N
    # Faster collapses the sampler: at 10, lego N=8 put 97% of the weight into one wide section
    # and lost 3.2 dB (docs/studies/figure6.md).
    lr_scale: float = 1.0  # the sampling network's learning rate ÷ the model's

    def validate(self) -> None:
        for key in ("width", "layers"):
            if getattr(self, key) < 1:
                raise ConfigValueError(key, "must be ≥ 1")
        if not 0.0 <= self.min_width < 1.0:
            raise ConfigValueError("min_width", "must be in [0, 1)")
        if self.lr_scale <= 0:
            raise ConfigValueError("lr_scale", "must be > 0")
        require_float32("lr_scale", self.lr_scale * 1e-3)  # × lr, in float32
        params = mlp_params(6 * (1 + 2 * BANDS), self.width, self.layers, 256)
        require_model_fits(self, {"width": 256, "layers": 6}, params)


@dataclass
class QuantileConfig(PaperConfig):
    kind: str = "quantile"
    bins: int = 64  # M density bins along [near, far]

    def validate(self) -> None:
        super().validate()
        if not 1 <= self.bins <= 1024:
            raise ConfigValueError("bins", "must be in 1..1024")


class SamplingNetwork(Sampler):
    """Predicts the posts of each ray from PE(d) ⊕ PE(o) (5 bands: 66 features).

    ReLU MLP (official: 6 Linear layers of width 256) with N outputs (``paper``) or M bin
    densities (``quantile``). The last layer starts at zero, so training starts from uniform
    sections either way.

    Example::

        net = SamplingNetwork(PaperConfig(width=32, layers=3), n=8)
        net.sample(rays).t.shape  # [n_rays, 9]
    """

    any_n = False  # N outputs: its trained N only

    def __init__(self, settings: PaperConfig, n: int):
        super().__init__(settings, n)
        self.min_width = settings.min_width
        self.bins = getattr(settings, "bins", 0)
        layers = settings.layers
        dims = [6 * (1 + 2 * BANDS)] + [settings.width] * (layers - 1) + [self.bins or n]
        mods: list[nn.Module] = []
        for i in range(layers):
            mods.append(nn.Linear(dims[i], dims[i + 1]))
            if i < layers - 1:
                mods.append(nn.ReLU())
        self.mlp = nn.Sequential(*mods)
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    def sample(
        self,
        rays: Rays,
        n: int | None = None,
        probe: Probe | None = None,
        generator: torch.Generator | None = None,
        train: bool = False,
    ) -> RaySamples:
        """Posts [n_rays, N+1] (differentiable with respect to the network's weights)."""
        return RaySamples(self(rays.origins, rays.directions, rays.near, rays.far, n))

    def forward(
        self,
        origins: Tensor,
        directions: Tensor,
        near: Tensor,
        far: Tensor,
        n_sections: int | None = None,
    ) -> Tensor:
        """origins, directions [n_rays, 3]; near, far [n_rays] → posts [n_rays, N+1] (N:
        ``n_sections``, any N for the quantile sampler, else the trained N)."""
        feats = torch.cat([encode(directions, BANDS), encode(origins, BANDS)], -1)
        probs = torch.softmax(self.mlp(feats), dim=-1)
        if not self.bins:
            return posts_from_fractions(probs, near, far, self.min_width)
        return quantile_posts(probs, near, far, n_sections or self.n, self.min_width)

    def evals_per_ray(self, n: int | None = None) -> int:
        return 1  # the network, once per ray

    def flops_per_ray(self, n: int | None, probe_flops: float) -> float:
        return float(linear_flops(self))


class QuantileNetwork(SamplingNetwork):
    """The N-agnostic sampling network: M bin densities, posts at their quantiles, any N."""

    any_n = True


def quantile_posts(
    density: Tensor, near: Tensor, far: Tensor, n_sections: int, min_width: float
) -> Tensor:
    """Posts at the quantiles i/N of a piecewise-constant density over M equal bins of [near, far].

    density: Tensor  # [n_rays, M], non-negative, summing to 1 along the last axis
    near, far: Tensor  # [n_rays]
    Returns posts [n_rays, N+1], monotone, posts[:, 0] = near and posts[:, -1] = far exactly,
    each section ≥ ``min_width`` · (far − near)/N (as `posts_from_fractions`). The quantiles of
    the piecewise-linear CDF are differentiable with respect to the density, so the sampler
    learns through the rendering loss at any N.
    """
    m = density.shape[-1]
    cdf = torch.cumsum(density, -1)  # [n_rays, M]: the CDF at the right edge of each bin
    u = torch.arange(1, n_sections, device=density.device, dtype=density.dtype) / n_sections
    u = u.expand(density.shape[0], -1).contiguous()  # [n_rays, N−1] interior quantiles
    # the bin holding each quantile (clamped: rounding can leave cdf[:, -1] just below 1)
    j = torch.searchsorted(cdf.detach(), u).clamp_max(m - 1)
    below = torch.gather(cdf, -1, j) - torch.gather(density, -1, j)  # CDF at the bin's left edge
    inside = (u - below) / torch.gather(density, -1, j).clamp_min(1e-12)
    q = (j.to(density.dtype) + inside.clamp(0.0, 1.0)) / m  # [n_rays, N−1] in [0, 1]
    zero, one = q.new_zeros(q.shape[0], 1), q.new_ones(q.shape[0], 1)
    frac = torch.diff(torch.cat([zero, q, one], -1), dim=-1).clamp_min(0.0)  # [n_rays, N]
    frac = frac / frac.sum(-1, keepdim=True)
    return posts_from_fractions(frac, near, far, min_width)
