"""The NeRF baseline (Mildenhall et al. 2020) in the same model protocol as `RadianceField`.

Two positional-encoding ReLU MLPs (coarse and fine), hierarchical sampling (stratified coarse
samples, then inverse-CDF importance samples from the coarse weights, NeRF's ``sample_pdf``) and
standard quadrature: α_i = 1 − exp(−σ_i·δ_i), δ_i the distance to the next sample and, for the
last one, to ``far`` (a bounded interval like AutoInt's, instead of NeRF's 1e10). Training
returns the fine and the coarse colour; the trainer's loss is the sum of both MSEs.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ..config import ConfigValueError
from .aabb import render_hits
from .compositing import composite, weights_from_optical_depth
from .field import STOP_GROUP, Rays
from .sampling import encode, stratified_samples, uniform_posts

POINTS_PER_PASS = 1 << 17  # MLP points per pass when rendering without gradients (memory cap)


@dataclass
class NerfConfig:
    width: int = 256  # hidden width of both MLPs
    layers: int = 8  # hidden ReLU layers of the density trunk
    skip: int = 4  # the encoded position re-enters after this many layers (0: no skip)
    position_bands: int = 10  # PE bands on x = o + t·d
    direction_bands: int = 4  # PE bands on the unit view direction (-1: no view input)
    coarse_samples: int = 64  # stratified samples per ray (coarse network)
    fine_samples: int = 128  # importance samples per ray added for the fine network (0: none)

    def validate(self) -> None:
        if self.width < 1 or self.layers < 1:
            raise ConfigValueError("width" if self.width < 1 else "layers", "must be ≥ 1")
        if not 0 <= self.skip < self.layers:
            raise ConfigValueError("skip", "must be in 0..layers-1")
        if self.position_bands < 0 or self.direction_bands < -1:
            raise ConfigValueError("position_bands", "bands must be ≥ 0 (directions: ≥ -1)")
        if self.coarse_samples < 2:
            raise ConfigValueError("coarse_samples", "must be ≥ 2")
        if self.fine_samples < 0:
            raise ConfigValueError("fine_samples", "must be ≥ 0")


class NerfMLP(nn.Module):
    """σ(x) and view-dependent colour c(x, d): [n, 3] points, [n, 3] unit directions → [n, 4].

    Trunk of ``layers`` ReLU layers with the encoded position concatenated again after layer
    ``skip``; σ = relu(linear(trunk)); colour = sigmoid(MLP(feature ⊕ PE(d))) with one hidden
    layer of width/2 (NeRF's ``use_viewdirs``), or sigmoid(linear(trunk)) without a view input.
    """

    def __init__(self, cfg: NerfConfig):
        super().__init__()
        self.cfg = cfg
        pos = 3 * (1 + 2 * cfg.position_bands)
        w = cfg.width
        dims = [pos] + [
            w + (pos if cfg.skip and i == cfg.skip else 0) for i in range(1, cfg.layers)
        ]
        self.trunk = nn.ModuleList(nn.Linear(d, w) for d in dims)
        self.sigma = nn.Linear(w, 1)
        if cfg.direction_bands >= 0:
            self.feature = nn.Linear(w, w)
            self.view = nn.Linear(w + 3 * (1 + 2 * cfg.direction_bands), w // 2 or 1)
            self.rgb = nn.Linear(w // 2 or 1, 3)
        else:
            self.rgb = nn.Linear(w, 3)

    def forward(self, x: Tensor, d: Tensor) -> Tensor:
        px = encode(x, self.cfg.position_bands)
        h = px
        for i, layer in enumerate(self.trunk):
            if self.cfg.skip and i == self.cfg.skip:
                h = torch.cat([h, px], -1)
            h = torch.relu(layer(h))
        sigma = torch.relu(self.sigma(h))
        if self.cfg.direction_bands >= 0:
            v = torch.cat([self.feature(h), encode(d, self.cfg.direction_bands)], -1)
            h = torch.relu(self.view(v))
        return torch.cat([sigma, torch.sigmoid(self.rgb(h))], -1)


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


class Nerf(nn.Module):
    """The NeRF baseline: coarse and fine `NerfMLP` with hierarchical sampling."""

    def __init__(self, cfg: NerfConfig):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        self.coarse = NerfMLP(cfg)
        self.fine = NerfMLP(cfg) if cfg.fine_samples else None

    @property
    def nominal_evals(self) -> int:
        """Network evaluations per ray: coarse samples, plus coarse + fine for the fine net."""
        c, f = self.cfg.coarse_samples, self.cfg.fine_samples
        return c + (c + f if f else 0)

    def _shade(self, net: NerfMLP, rays: Rays, t: Tensor, background) -> dict[str, Tensor]:
        """Quadrature at sorted samples t [n_rays, S] → rgb [n, 3], acc [n], depth [n]."""
        x = rays.origins.unsqueeze(1) + t.unsqueeze(-1) * rays.directions.unsqueeze(1)
        d = nn.functional.normalize(rays.directions, dim=-1).unsqueeze(1).expand_as(x)
        x, d = x.reshape(-1, 3), d.reshape(-1, 3)
        if torch.is_grad_enabled():
            raw = net(x, d)
        else:
            parts = [
                net(x[i : i + POINTS_PER_PASS], d[i : i + POINTS_PER_PASS])
                for i in range(0, len(x), POINTS_PER_PASS)
            ]
            raw = torch.cat(parts) if parts else net(x, d)
        raw = raw.view(*t.shape, 4)
        delta = torch.cat([t[:, 1:], rays.far.unsqueeze(-1).to(t)], -1) - t
        w, t_end = weights_from_optical_depth(raw[..., 0] * delta.clamp_min(0.0))
        out = composite(w, raw[..., 1:], t_end, background, t)
        out["weights"] = w
        return out

    def _render(self, rays: Rays, background, generator, jitter: bool) -> dict[str, Tensor]:
        posts = uniform_posts(rays.near, rays.far, self.cfg.coarse_samples)
        t_c = stratified_samples(posts, 1, generator, jitter).squeeze(-1)  # [n, Nc]
        coarse = self._shade(self.coarse, rays, t_c, background)
        if self.fine is None:
            return coarse
        mids = 0.5 * (t_c[:, 1:] + t_c[:, :-1])
        t_f = sample_pdf(
            mids, coarse["weights"][:, 1:-1], self.cfg.fine_samples, not jitter, generator
        )
        t = torch.sort(torch.cat([t_c, t_f], -1), -1).values  # [n, Nc + Nf]
        fine = self._shade(self.fine, rays, t, background)
        fine["rgb_coarse"] = coarse["rgb"]
        return fine

    # -- the model protocol of the trainer and renderer --------------------------------------
    def render_train(self, rays: Rays, background, generator: torch.Generator | None = None):
        """Training render: ``rgb`` (fine) and ``rgb_coarse`` [n_rays, 3] (both enter the loss),
        ``acc``, ``depth`` [n_rays]; rays with an empty interval cost nothing."""
        return render_hits(self._render, rays, background, generator, True)

    def render(
        self,
        rays: Rays,
        background=None,
        n_sections: int | None = None,
        dtype: torch.dtype | None = None,
        early_stop: float = 0.0,
        stop_group: int = STOP_GROUP,
    ) -> dict[str, Tensor]:
        """Evaluation render (sample midpoints, no jitter): rgb [n, 3], depth [n], acc [n],
        ``negative_sections`` (always 0), ``evals_per_ray`` (nominal: Nc + Nc + Nf) and
        ``evals_per_ray_actual`` (mean over the rays; empty-interval rays count 0).
        ``n_sections``, ``dtype``, ``early_stop`` and ``stop_group`` are AutoInt's options and
        ignored here (NeRF's quadrature has no cancellation to fix in float64).

        Example::

            model = Nerf(NerfConfig(width=32, layers=2, skip=0))
            model.render(rays, torch.ones(3))["evals_per_ray"]  # tensor(256)
        """

        def run(r: Rays, bg) -> dict[str, Tensor]:
            out = self._render(r, bg, None, False)
            out["evals_per_ray_actual"] = torch.tensor(float(self.nominal_evals))
            return out

        out = render_hits(run, rays, background)
        out["negative_sections"] = torch.tensor(0)
        out["evals_per_ray"] = torch.tensor(self.nominal_evals)
        return out
