"""Section boundaries (posts) along rays and samples inside sections.

The sampling network of the paper (supplement §3) predicts the N section lengths of each ray
from its encoded origin and direction; it is run once per ray and learns only through the
rendering loss (gradients reach it through the sample positions and the section lengths).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ..engine import positional_encoding


def posts_from_fractions(frac: Tensor, near: Tensor, far: Tensor, min_width: float) -> Tensor:
    """Monotone posts spanning exactly [near, far].

    frac: Tensor  # [n_rays, N], positive, summing to 1 along the last axis
    near, far: Tensor  # [n_rays]
    min_width: each section gets at least this fraction of (far − near)/N
    Returns posts [n_rays, N+1] with posts[:, 0] = near and posts[:, -1] = far exactly. A ray
    with near ≥ far gets N zero-length sections at near.
    """
    n = frac.shape[-1]
    length = (far - near).clamp_min(0.0).unsqueeze(-1)  # [n_rays, 1]
    widths = length * (min_width / n + (1.0 - min_width) * frac)
    posts = torch.cat([torch.zeros_like(length), torch.cumsum(widths, -1)], -1)
    posts = near.unsqueeze(-1) + posts
    end = torch.maximum(near, far).unsqueeze(-1)
    return torch.cat([posts[..., :-1].minimum(end), end], -1)


def uniform_posts(near: Tensor, far: Tensor, n_sections: int) -> Tensor:
    """Equal sections: posts [n_rays, N+1] from near [n_rays] and far [n_rays]."""
    frac = torch.full(
        (near.shape[0], n_sections), 1.0 / n_sections, dtype=near.dtype, device=near.device
    )
    return posts_from_fractions(frac, near, far, 0.0)


def stratified_samples(
    posts: Tensor, per_section: int, generator: torch.Generator | None = None, jitter: bool = True
) -> Tensor:
    """``per_section`` stratified samples inside every section.

    posts: Tensor  # [n_rays, N+1]
    Returns t [n_rays, N, K]: t = t_i + (k + u)/K · (t_{i+1} − t_i), u ~ U[0, 1) (u = ½ when
    ``jitter`` is off). Differentiable with respect to the posts.
    """
    lo, width = posts[..., :-1], posts[..., 1:] - posts[..., :-1]
    shape = (*lo.shape, per_section)
    if jitter:
        dev = generator.device if generator is not None else posts.device
        u = torch.rand(shape, generator=generator, dtype=posts.dtype, device=dev).to(posts.device)
    else:
        u = torch.full(shape, 0.5, device=posts.device, dtype=posts.dtype)
    k = torch.arange(per_section, device=posts.device, dtype=posts.dtype)
    return lo.unsqueeze(-1) + (k + u) / per_section * width.unsqueeze(-1)


def encode(x: Tensor, bands: int) -> Tensor:
    """The ray-feature encoding of the sampling network and the NeRF baseline: the engine's
    `positional_encoding`, unnormalised, sines before cosines ``[x, sin(2^k x)…, cos(2^k x)…]``:
    [..., d] → [..., d(1+2L)]."""
    return positional_encoding(x, bands, normalize=False, interleave=False)


class SamplingNetwork(nn.Module):
    """Predicts the posts of each ray from PE(d) ⊕ PE(o) (5 bands: 66 features).

    ReLU MLP (official: 6 Linear layers of width 256). ``bins`` = 0: the paper's sampler, N
    section fractions (a softmax, so posts are monotone by construction), for its N only.
    ``bins`` = M > 0: the N-agnostic sampler, a density over M equal bins of [near, far] whose
    quantiles give the posts for any N (`quantile_posts`). The last layer starts at zero, so
    training starts from uniform sections either way.
    """

    def __init__(
        self,
        n_sections: int,
        width: int = 256,
        layers: int = 6,
        bands: int = 5,
        min_width: float = 0.05,
        bins: int = 0,
    ):
        super().__init__()
        self.n_sections, self.bands, self.min_width, self.bins = n_sections, bands, min_width, bins
        dims = [6 * (1 + 2 * bands)] + [width] * (layers - 1) + [bins or n_sections]
        mods: list[nn.Module] = []
        for i in range(layers):
            mods.append(nn.Linear(dims[i], dims[i + 1]))
            if i < layers - 1:
                mods.append(nn.ReLU())
        self.mlp = nn.Sequential(*mods)
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    def serves(self, n_sections: int | None) -> bool:
        """Whether this sampler places the posts for ``n_sections`` (None: the trained N)."""
        return bool(self.bins) or n_sections in (None, self.n_sections)

    def forward(
        self,
        origins: Tensor,
        directions: Tensor,
        near: Tensor,
        far: Tensor,
        n_sections: int | None = None,
    ) -> Tensor:
        """origins, directions [n_rays, 3]; near, far [n_rays] → posts [n_rays, N+1] (N:
        ``n_sections``, any N for the N-agnostic sampler, else the trained N)."""
        feats = torch.cat([encode(directions, self.bands), encode(origins, self.bands)], -1)
        probs = torch.softmax(self.mlp(feats), dim=-1)
        if not self.bins:
            return posts_from_fractions(probs, near, far, self.min_width)
        return quantile_posts(probs, near, far, n_sections or self.n_sections, self.min_width)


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
