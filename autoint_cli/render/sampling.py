"""Section boundaries (posts) along rays and samples inside sections: the helpers the
samplers (`render.samplers`) and the models share."""

from __future__ import annotations

import torch
from torch import Tensor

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
