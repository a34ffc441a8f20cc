"""The NeRF baseline (Mildenhall et al. 2020) in the same model protocol as `RadianceField`.

As NeRF's ``render_rays``/``raw2outputs``: positional-encoding ReLU MLPs at the points its
sampler places (`render.samplers`; the default, ``coarse-fine``, is NeRF's own: coarse samples at
``linspace(near, far)``, stratified in training, then inverse-CDF importance samples from the
coarse network's weights). A sampler that probes the field (coarse-fine, hierarchical) gets the
coarse network as its probe and the fine network renders; any other sampler's points are
rendered by the one (coarse) network. Quadrature α_i = 1 − exp(−relu(σ_i + ε_i)·δ_i·‖d‖), δ_i
the distance to the next sample and 1e10 for the last one, ε_i ~ N(0, raw_noise_std²) in
training only. The view input is the unit *world* direction (`Rays.viewdirs`: before the NDC
warp on LLFF), as NeRF's ``viewdirs``. With a probe, training returns the fine and the coarse
colour; the loss is the sum of both MSEs.
The positional encoding orders its features [x, sin(2^k x)…, cos(2^k x)…] where NeRF interleaves
sin and cos per band: a fixed permutation of the first layer's inputs, nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field as _field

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
from .samplers import Sampler, build_sampler
from .samplers.base import AllMax, RaySampleFn, param_groups
from .samplers.coarse_fine import CoarseFineConfig
from .sampling import encode
from .spec import ModelSpec

POINTS_PER_PASS = 1 << 17  # MLP points per pass when rendering without gradients (memory cap)
STOP_GROUP = 16  # points per ray evaluated together between early-termination checks
LAST_DELTA = 1e10  # NeRF's length of the last sample's interval (it takes what is left)


@dataclass
class NerfConfig:
    width: int = 256  # hidden width of both MLPs
    layers: int = 8  # hidden ReLU layers of the density trunk
    skip: int = 4  # NeRF's skips=[skip]: PE(x) joins the output of trunk layer `skip` (0: none)
    position_bands: int = 10  # PE bands on x = o + t·d
    direction_bands: int = 4  # PE bands on the unit view direction (-1: no view input)
    # N + 1 points per ray the sampler places (coarse-fine: its coarse pass, to which it adds
    # sampler.fine importance samples)
    samples: int = 64
    raw_noise_std: float = 0.0  # training noise on raw σ (NeRF: 1.0 on LLFF, 0 on Blender)
    # where the points go: sampler.kind picks a registered sampler, the other keys are its
    # settings (default: NeRF's coarse + fine sampling)
    sampler: CoarseFineConfig = _field(default_factory=CoarseFineConfig)

    def validate(self) -> None:
        if self.width < 1 or self.layers < 1:
            raise ConfigValueError("width" if self.width < 1 else "layers", "must be ≥ 1")
        if self.skip and not 0 < self.skip < self.layers - 1:
            raise ConfigValueError("skip", "must be 0 (none) or in 1..layers-2")
        if self.position_bands < 0 or self.direction_bands < -1:
            raise ConfigValueError("position_bands", "bands must be ≥ 0 (directions: ≥ -1)")
        if self.samples < 2:
            raise ConfigValueError("samples", "must be ≥ 2")
        if self.raw_noise_std < 0:
            raise ConfigValueError("raw_noise_std", "must be ≥ 0")
        # two MLPs (coarse, fine) of the trunk's size; the sample count scales each ray's cost
        inputs = 3 + 6 * self.position_bands + 3 + 6 * max(self.direction_bands, 0)
        params = 2 * mlp_params(inputs, self.width, self.layers + 2, 4)
        sizes = {"width": 256, "layers": 8, "position_bands": 10, "direction_bands": 4}
        require_model_fits(self, sizes, params)
        per_ray = self.samples * self.width * 4 * 2
        require_fits("samples", self.samples, per_ray, "one ray's activations")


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


class Nerf(nn.Module):
    """The NeRF baseline: `NerfMLP` at the points of its sampler (default: NeRF's coarse/fine).

    Example::

        cfg = NerfConfig(width=32, layers=2, skip=0, samples=8, sampler=CoarseFineConfig(fine=8))
        model = Nerf(cfg)
        model.render(rays, torch.ones(3)).evals_per_ray  # 8 + (8 + 8) = 24
    """

    def __init__(self, cfg: NerfConfig):
        super().__init__()
        cfg.validate()
        cfg.sampler.validate()
        self.cfg = cfg
        self.coarse = NerfMLP(cfg)  # the probe where the sampler probes, else the renderer
        built: Sampler = build_sampler(cfg.sampler, cfg.samples - 1)
        built.reads = "points"
        self.fine = NerfMLP(cfg) if built.probes else None
        self.sampler = built

    @property
    def nominal_evals(self) -> int:
        """Network evaluations per ray: the points rendered, plus the sampler's (coarse-fine:
        the coarse pass)."""
        return self.sampler.points() + self.sampler.evals_per_ray()

    def param_groups(self, lr: float) -> list[dict]:
        return param_groups(self, self.sampler, lr)

    def prepare_training(self, sample: RaySampleFn) -> None:
        self.sampler.prepare_training(sample)

    def after_step(self, all_max: AllMax | None = None) -> None:
        self.sampler.after_step(all_max)

    def probe(self, rays: Rays, t: Tensor) -> Tensor:
        """τ [n_rays, P−1] of the intervals between the points ``t`` [n_rays, P], from the
        coarse network's quadrature (no autograd, no noise)."""
        with torch.no_grad():
            return self._shade(self.coarse, rays, t, None, None, False)["tau"][:, :-1]

    def _shade(
        self,
        net: NerfMLP,
        rays: Rays,
        t: Tensor,
        background,
        generator,
        train: bool,
        valid: Tensor | None = None,
        stop: float = 0.0,
    ) -> dict[str, Tensor]:
        """Quadrature at sorted samples t [n_rays, S] → rgb [n, 3], acc [n], depth [n]; with
        ``valid`` [n_rays, S] only those points are evaluated (σ = 0 elsewhere), and with
        ``stop`` > 0 a ray's later points are skipped once its transmittance is below it.
        ``evals``: the points evaluated (0-dim)."""
        delta = torch.cat([t[:, 1:] - t[:, :-1], torch.full_like(t[:, :1], LAST_DELTA)], -1)
        delta = delta.clamp_min(0.0) * rays.directions.norm(dim=-1, keepdim=True)
        if valid is None:
            raw = self._raw(net, rays, t).view(*t.shape, 4)
            evaluated, evals = None, torch.tensor(float(t.numel()))
        else:
            raw, evaluated = self._raw_valid(net, rays, t, valid, delta, stop)
            evals = evaluated.sum().to(t.dtype)
        sigma = raw[..., 0]
        if train and self.cfg.raw_noise_std > 0:
            dev = generator.device if generator is not None else t.device
            noise = torch.randn(t.shape, generator=generator, dtype=t.dtype, device=dev)
            sigma = sigma + self.cfg.raw_noise_std * noise.to(t.device)
        if evaluated is not None:
            sigma = torch.where(evaluated, sigma, 0.0)  # skipped points: empty space
        tau = torch.relu(sigma) * delta
        w, t_end = weights_from_optical_depth(tau)
        out = composite(w, torch.sigmoid(raw[..., 1:]), t_end, background, t)
        out["weights"], out["tau"], out["samples"], out["evals"] = w, tau, t, evals
        return out

    def _raw(self, net: NerfMLP, rays: Rays, t: Tensor) -> Tensor:
        """Raw outputs [n_rays·S, 4] at every point (in passes of `POINTS_PER_PASS` without
        autograd)."""
        x = rays.origins.unsqueeze(1) + t.unsqueeze(-1) * rays.directions.unsqueeze(1)
        d = rays.view_directions().unsqueeze(1).expand_as(x)
        return _net_points(net, x.reshape(-1, 3), d.reshape(-1, 3))

    def _raw_valid(
        self, net: NerfMLP, rays: Rays, t: Tensor, valid: Tensor, delta: Tensor, stop: float
    ) -> tuple[Tensor, Tensor]:
        """Raw outputs [n_rays, S, 4] at the valid points only (zeros elsewhere), in groups of
        `STOP_GROUP` points per ray, skipping the rays whose transmittance fell below ``stop``;
        and the mask of the points evaluated [n_rays, S]."""
        n, s = t.shape
        raw = t.new_zeros(n, s, 4)
        done = torch.zeros_like(valid)
        depth = t.new_zeros(n)  # optical depth so far (no autograd: it only decides)
        views = rays.view_directions()
        group = STOP_GROUP if stop > 0 else s
        for c in range(0, s, max(group, 1)):
            cols = slice(c, c + group)
            live = valid[:, cols]
            if stop > 0:
                live = live & (torch.exp(-depth) >= stop)[:, None]
            rows, j = live.nonzero(as_tuple=True)
            if len(rows):
                j = j + c
                x = rays.origins[rows] + t[rows, j, None] * rays.directions[rows]
                raw = raw.index_put((rows, j), _net_points(net, x, views[rows]).to(raw.dtype))
                done = done.index_put((rows, j), torch.ones_like(rows, dtype=torch.bool))
            if stop > 0:
                tau = torch.relu(raw[:, cols, 0].detach()) * delta[:, cols]
                depth = depth + torch.where(done[:, cols], tau, 0.0).sum(-1)
        return raw, done

    def _render(self, rays: Rays, background, generator, train: bool) -> dict[str, Tensor]:
        coarse: dict[str, Tensor] = {}

        def probe(r: Rays, t: Tensor) -> Tensor:  # the coarse network's render, kept
            coarse.update(self._shade(self.coarse, r, t, background, generator, train))
            return coarse["tau"][:, :-1]

        samples = self.sampler.sample(rays, None, probe, generator, train)
        net = self.fine if self.fine is not None else self.coarse
        out = self._shade(
            net, rays, samples.t, background, generator, train, samples.valid, samples.stop
        )
        if coarse:
            out["rgb_coarse"] = coarse["rgb"]
        return out

    # -- the model contract (render/model.py) ------------------------------------------------
    def render_train(
        self, rays: Rays, background, generator: torch.Generator | None = None
    ) -> TrainOutput:
        """Training render: ``rgb`` (fine) and ``rgb_coarse`` [n_rays, 3] both enter the loss;
        ``acc``, ``depth`` [n_rays]; rays with an empty interval cost nothing."""
        self.sampler.observe(rays, self.probe)  # e.g. the grid sampler's pass
        rays = self.sampler.narrow(rays, train=True)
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
        ``evals_per_ray`` (nominal: Nc + Nc + Nf) and ``evals_per_ray_actual`` (mean over the
        rays; empty-interval rays count 0); with ``keep_samples`` the points and their weights.
        NeRF has no section sweep, early termination or precision switch: options of another
        model (e.g. `FieldRenderOptions` set away from its defaults) are a ``ValueError``.

        Example::

            model = Nerf(NerfConfig(width=32, layers=2, skip=0))
            model.render(rays, torch.ones(3)).evals_per_ray  # 256
        """
        asked = unsupported(options)
        if asked:
            raise ValueError(f"NeRF renders have no {', '.join(asked)} option")

        def run(r: Rays, bg) -> dict[str, Tensor]:
            out = self._render(r, bg, None, False)
            placed = self.sampler.evals_per_ray() * len(r)  # e.g. the coarse pass
            out["evals_per_ray_actual"] = (out.pop("evals") + placed) / max(len(r), 1)
            return out

        out = render_hits(run, self.sampler.narrow(rays), background)
        keep = options.keep_samples
        return RenderOutput(
            out["rgb"],
            out["depth"],
            out["acc"],
            self.nominal_evals,
            out["evals_per_ray_actual"],
            samples=out["samples"] if keep else None,
            weights=out["weights"] if keep else None,
        )

    def flops_per_ray(self, options: RenderOptions) -> float:
        """Matmul FLOPs per ray of `render`: one MLP evaluation per point rendered, plus what
        the sampler adds (its network; its probe points, one coarse-network evaluation each)."""
        net = self.fine if self.fine is not None else self.coarse
        points = linear_flops(net) * self.sampler.points()
        return float(points + self.sampler.flops_per_ray(None, linear_flops(self.coarse)))


def _net_points(net: NerfMLP, x: Tensor, d: Tensor) -> Tensor:
    """``net`` at points x [k, 3] with view directions d [k, 3] → raw [k, 4], in passes of
    `POINTS_PER_PASS` points without autograd (memory)."""
    if torch.is_grad_enabled() or len(x) <= POINTS_PER_PASS:
        return net(x, d)
    parts = [
        net(x[i : i + POINTS_PER_PASS], d[i : i + POINTS_PER_PASS])
        for i in range(0, len(x), POINTS_PER_PASS)
    ]
    return torch.cat(parts)


NERF = ModelSpec(
    "nerf",
    "NeRF",
    NerfConfig,
    Nerf,
    summary=lambda c, n: (
        f"NeRF {c.samples}+{c.sampler.fine} samples"
        if c.sampler.kind == "coarse-fine"
        else f"NeRF {c.samples} samples, {c.sampler.kind} sampler"
    ),
    flop_width=lambda c: c.width,
)
