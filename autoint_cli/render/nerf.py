"""The NeRF baseline (Mildenhall et al. 2020) in the same model protocol as `RadianceField`.

As NeRF's ``render_rays``/``raw2outputs``: two positional-encoding ReLU MLPs (coarse and fine);
coarse samples at ``linspace(near, far)`` (stratified inside the bins between their midpoints in
training, exactly the linspace in evaluation), then inverse-CDF importance samples from the coarse
weights (``sample_pdf``); quadrature α_i = 1 − exp(−relu(σ_i + ε_i)·δ_i·‖d‖), δ_i the distance to
the next sample and 1e10 for the last one, ε_i ~ N(0, raw_noise_std²) in training only. The view
input is the unit *world* direction (`Rays.viewdirs`: before the NDC warp on LLFF), as NeRF's
``viewdirs``. Training returns the fine and the coarse colour; the loss is the sum of both MSEs.
The positional encoding orders its features [x, sin(2^k x)…, cos(2^k x)…] where NeRF interleaves
sin and cos per band: a fixed permutation of the first layer's inputs, nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ..budget import mlp_params, require_fits, require_model_fits
from ..config import ConfigValueError
from ..rays import Rays
from .aabb import render_hits
from .compositing import composite, weights_from_optical_depth
from .model import (
    AS_TRAINED,
    RenderOptions,
    RenderOutput,
    TrainOutput,
    linear_flops,
    train_output,
    unsupported,
)
from .sampling import encode, stratified_samples, uniform_posts
from .spec import ModelSpec

POINTS_PER_PASS = 1 << 17  # MLP points per pass when rendering without gradients (memory cap)
LAST_DELTA = 1e10  # NeRF's length of the last sample's interval (it takes what is left)


@dataclass
class NerfConfig:
    width: int = 256  # hidden width of both MLPs
    layers: int = 8  # hidden ReLU layers of the density trunk
    skip: int = 4  # NeRF's skips=[skip]: PE(x) joins the output of trunk layer `skip` (0: none)
    position_bands: int = 10  # PE bands on x = o + t·d
    direction_bands: int = 4  # PE bands on the unit view direction (-1: no view input)
    coarse_samples: int = 64  # stratified samples per ray (coarse network)
    fine_samples: int = 128  # importance samples per ray added for the fine network (0: none)
    raw_noise_std: float = 0.0  # training noise on raw σ (NeRF: 1.0 on LLFF, 0 on Blender)

    def validate(self) -> None:
        if self.width < 1 or self.layers < 1:
            raise ConfigValueError("width" if self.width < 1 else "layers", "must be ≥ 1")
        if self.skip and not 0 < self.skip < self.layers - 1:
            raise ConfigValueError("skip", "must be 0 (none) or in 1..layers-2")
        if self.position_bands < 0 or self.direction_bands < -1:
            raise ConfigValueError("position_bands", "bands must be ≥ 0 (directions: ≥ -1)")
        if self.coarse_samples < 2:
            raise ConfigValueError("coarse_samples", "must be ≥ 2")
        if self.fine_samples < 0:
            raise ConfigValueError("fine_samples", "must be ≥ 0")
        if self.raw_noise_std < 0:
            raise ConfigValueError("raw_noise_std", "must be ≥ 0")
        # two MLPs (coarse, fine) of the trunk's size; the sample counts scale each ray's cost
        inputs = 3 + 6 * self.position_bands + 3 + 6 * max(self.direction_bands, 0)
        params = 2 * mlp_params(inputs, self.width, self.layers + 2, 4)
        sizes = {"width": 256, "layers": 8, "position_bands": 10, "direction_bands": 4}
        require_model_fits(self, sizes, params)
        per_ray = (self.coarse_samples + self.fine_samples) * self.width * 4 * 2
        require_fits("coarse_samples" if self.coarse_samples > self.fine_samples
                     else "fine_samples", self.coarse_samples + self.fine_samples, per_ray,
                     "one ray's activations")  # fmt: skip


class NerfMLP(nn.Module):
    """Raw σ(x) and colour logits c(x, d): [n, 3] points, [n, 3] unit directions → [n, 4].

    Trunk of ``layers`` ReLU layers; the encoded position is concatenated to the output of
    layer ``skip`` (NeRF's ``skips=[4]``: input widths [63, 256, 256, 256, 256, 319, 256, 256]).
    σ_raw = linear(trunk); colour logits = MLP(feature ⊕ PE(d)) with one hidden ReLU layer of
    width/2 (NeRF's ``use_viewdirs``), or linear(trunk) without a view input. The activations
    (relu on σ after the noise, sigmoid on colour) are the renderer's, as in NeRF.
    """

    def __init__(self, cfg: NerfConfig):
        super().__init__()
        self.cfg = cfg
        pos = 3 * (1 + 2 * cfg.position_bands)
        w = cfg.width
        dims = [pos] + [
            w + (pos if cfg.skip and i == cfg.skip + 1 else 0) for i in range(1, cfg.layers)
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
            h = torch.relu(layer(h))
            if self.cfg.skip and i == self.cfg.skip:
                h = torch.cat([px, h], -1)
        sigma = self.sigma(h)
        if self.cfg.direction_bands >= 0:
            v = torch.cat([self.feature(h), encode(d, self.cfg.direction_bands)], -1)
            h = torch.relu(self.view(v))
        return torch.cat([sigma, self.rgb(h)], -1)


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


def coarse_samples(
    near: Tensor, far: Tensor, n: int, generator: torch.Generator | None, jitter: bool
) -> Tensor:
    """NeRF's coarse samples t [n_rays, n] from near, far [n_rays]: ``linspace(near, far, n)``;
    with ``jitter`` one uniform sample in each bin between the midpoints of that linspace (the
    first and last bins end at near and far), as NeRF's ``perturb``.

    Example::

        >>> coarse_samples(torch.tensor([2.0]), torch.tensor([6.0]), 3, None, False)
        tensor([[2., 4., 6.]])
    """
    posts = uniform_posts(near, far, n - 1)  # the linspace, exact at near and far
    if not jitter:
        return posts
    mids = 0.5 * (posts[:, 1:] + posts[:, :-1])
    bins = torch.cat([posts[:, :1], mids, posts[:, -1:]], -1)  # [n_rays, n+1]
    return stratified_samples(bins, 1, generator, True).squeeze(-1)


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

    def _shade(
        self, net: NerfMLP, rays: Rays, t: Tensor, background, generator, train: bool
    ) -> dict[str, Tensor]:
        """Quadrature at sorted samples t [n_rays, S] → rgb [n, 3], acc [n], depth [n]."""
        x = rays.origins.unsqueeze(1) + t.unsqueeze(-1) * rays.directions.unsqueeze(1)
        d = rays.view_directions().unsqueeze(1).expand_as(x)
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
        delta = torch.cat([t[:, 1:] - t[:, :-1], torch.full_like(t[:, :1], LAST_DELTA)], -1)
        delta = delta.clamp_min(0.0) * rays.directions.norm(dim=-1, keepdim=True)
        sigma = raw[..., 0]
        if train and self.cfg.raw_noise_std > 0:
            dev = generator.device if generator is not None else t.device
            noise = torch.randn(t.shape, generator=generator, dtype=t.dtype, device=dev)
            sigma = sigma + self.cfg.raw_noise_std * noise.to(t.device)
        w, t_end = weights_from_optical_depth(torch.relu(sigma) * delta)
        out = composite(w, torch.sigmoid(raw[..., 1:]), t_end, background, t)
        out["weights"] = w
        return out

    def _render(self, rays: Rays, background, generator, train: bool) -> dict[str, Tensor]:
        t_c = coarse_samples(rays.near, rays.far, self.cfg.coarse_samples, generator, train)
        coarse = self._shade(self.coarse, rays, t_c, background, generator, train)
        if self.fine is None:
            return coarse
        mids = 0.5 * (t_c[:, 1:] + t_c[:, :-1])
        t_f = sample_pdf(
            mids, coarse["weights"][:, 1:-1], self.cfg.fine_samples, not train, generator
        )
        t = torch.sort(torch.cat([t_c, t_f], -1), -1).values  # [n, Nc + Nf]
        fine = self._shade(self.fine, rays, t, background, generator, train)
        fine["rgb_coarse"] = coarse["rgb"]
        return fine

    # -- the model contract (render/model.py) ------------------------------------------------
    def render_train(
        self, rays: Rays, background, generator: torch.Generator | None = None
    ) -> TrainOutput:
        """Training render: ``rgb`` (fine) and ``rgb_coarse`` [n_rays, 3] both enter the loss;
        ``acc``, ``depth`` [n_rays]; rays with an empty interval cost nothing."""
        out = render_hits(self._render, rays, background, generator, True)
        return train_output(out, ("rgb", "rgb_coarse") if self.fine is not None else ("rgb",))

    forward = render_train  # DDP calls forward

    def render(
        self,
        rays: Rays,
        background=None,
        options: RenderOptions = AS_TRAINED,
    ) -> RenderOutput:
        """Evaluation render (deterministic: coarse samples at linspace(near, far), fine at
        NeRF's ``det`` inverse-CDF quantiles, no σ noise): rgb [n, 3], depth [n], acc [n],
        ``negative_sections`` (always 0), ``evals_per_ray`` (nominal: Nc + Nc + Nf) and
        ``evals_per_ray_actual`` (mean over the rays; empty-interval rays count 0). NeRF has no
        sections, sampler, early termination or precision switch: options of another model
        (e.g. `FieldRenderOptions` set away from its defaults) are a ``ValueError``.

        Example::

            model = Nerf(NerfConfig(width=32, layers=2, skip=0))
            model.render(rays, torch.ones(3)).evals_per_ray  # 256
        """
        asked = unsupported(options)
        if asked:
            raise ValueError(f"NeRF renders have no {', '.join(asked)} option")

        def run(r: Rays, bg) -> dict[str, Tensor]:
            out = self._render(r, bg, None, False)
            out["evals_per_ray_actual"] = torch.tensor(float(self.nominal_evals))
            return out

        out = render_hits(run, rays, background)
        return RenderOutput(
            out["rgb"],
            out["depth"],
            out["acc"],
            torch.tensor(0),
            self.nominal_evals,
            out["evals_per_ray_actual"],
        )

    def flops_per_ray(self, options: RenderOptions) -> float:
        """Matmul FLOPs per ray of `render`: one MLP evaluation (coarse and fine have the same
        shape) per nominal evaluation."""
        nets = [self.coarse] + ([self.fine] if self.fine is not None else [])
        per_eval = sum(linear_flops(m) for m in nets) / len(nets)
        return per_eval * float(self.nominal_evals)


NERF = ModelSpec(
    "nerf",
    "NeRF",
    NerfConfig,
    Nerf,
    summary=lambda c, n: f"NeRF {c.coarse_samples}+{c.fine_samples} samples",
    flop_width=lambda c: c.width,
)
