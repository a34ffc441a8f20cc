"""The AutoInt radiance field: integral networks for density and colour along rays.

Input of the integral networks, per point: ``[t, o (3), d (3), ω (6)]`` (13 features), where
``x = o + t·d`` is encoded with a normalised positional encoding (10 bands → 63 features) and the
ray-orientation code ω with 4 bands (→ 54), 117 features in all as in the paper. Only ``t`` is
integrated; o, d and ω are conditioning inputs with no derivative streams. The networks' layouts
are in `render.field_networks`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor, nn

from ..budget import mlp_params, require_float32, require_model_fits
from ..config import ConfigValueError
from ..rays import Rays
from .aabb import render_hits
from .compositing import add_background, composite, safe_divide, weights_from_optical_depth
from .field_networks import (
    IN_FEATURES,
    ColourViewNetwork,
    FieldNetwork,
    phi_inference,
)
from .grid import BOUNDS_RAYS, DensityGrid, grid_densities
from .hierarchical import field_phi_sigma, hierarchical_posts
from .model import RenderOptions, RenderOutput, TrainOutput, linear_flops, train_output, unsupported
from .sampling import SamplingNetwork, stratified_samples, uniform_posts
from .spec import ModelSpec, Sections

STOP_GROUP = 8  # sections evaluated together between early-termination checks
#: the activations of the integral networks (`engine.ACTIVATIONS`; a test checks they agree)
ActivationName = Literal["swish", "sine", "softplus", "tanh", "sigmoid", "relu"]


@dataclass
class FieldConfig:
    n_sections: int = 32  # N: sections per ray (rendering evaluates Φ at the N+1 posts)
    samples_per_section: int = 4  # K: grad-network samples per section in training
    width: int = 256  # hidden width of each integral network
    layers: int = 10  # Linear layers of each integral network
    activation: ActivationName = "swish"  # activation of the integral networks
    position_bands: int = 10  # normalised PE bands on x = o + t·d
    orientation_bands: int = 4  # PE bands on the 6-D ray-orientation code (0: no view input)
    # all: every output sees ω (the paper); colour: σ from the position alone, ω enters the
    # colour only (NeRF's layout; with shared_trunk a colour head on the trunk's features)
    view_input: Literal["all", "colour"] = "all"
    shared_trunk: bool = False  # one network with 4 outputs instead of separate σ and colour
    use_sampler: bool = True  # learn the section boundaries (else uniform posts)
    sampler_width: int = 256  # hidden width of the sampling network
    sampler_layers: int = 6  # Linear layers of the sampling network
    min_section_width: float = 0.05  # each section ≥ this fraction of (far − near)/N
    # Faster collapses the sampler: at 10, lego N=8 put 97% of the weight into one wide section
    # and lost 3.2 dB (docs/results.md, "Figure 6: the sampling network per N").
    sampler_lr_scale: float = 1.0  # the sampling network's learning rate ÷ the field's
    density_activation: Literal["relu", "softplus"] = "relu"  # relu (the paper), per section
    # paper: that N only; quantile: any N; hierarchical: no network, posts at the quantiles of
    # Φσ's own coarse pass at any N (render/hierarchical.py); grid: no network, posts at the
    # quantiles of a density grid fed by Φσ's exact bin integrals, any N (render/grid.py)
    sampler: Literal["paper", "quantile", "hierarchical", "grid"] = "paper"
    coarse_sections: int = 16  # hierarchical sampler: N_c coarse bins (N_c + 1 Φσ evaluations)
    hierarchical_floor: float = 0.1  # hierarchical sampler: ε of the pdf's uniform floor
    grid_resolution: int = 32  # grid sampler: R cells per axis of the training rays' box
    grid_fraction: float = 0.0625  # grid sampler: share of each batch's rays in the grid pass
    grid_bins: int = 64  # grid sampler: P bins of a grid-pass ray (P + 1 Φσ evaluations)
    grid_every: int = 1  # grid sampler: a grid pass every this many steps
    grid_decay: float = 0.98  # grid sampler: γ, each pass G ← γ·G, then max with what it found
    grid_samples: int = 64  # grid sampler: M lookups per ray that place the posts
    # grid sampler: clip (each ray's interval narrowed to the grid's visible span, N equal
    # sections across it), span (a section before and after that span, N − 2 equal sections
    # across it) or quantile (posts at the quantiles of the grid's weights)
    grid_posts: Literal["clip", "span", "quantile"] = "clip"
    grid_threshold: float = 0.01  # grid sampler, clip posts: grid bins of optical depth < this
    # grid sampler, clip/span posts: the visible span ends where the grid's weights along the
    # ray reach this share of their sum (lower: the sections end closer behind the surface)
    grid_span_end: float = 0.995
    # grid sampler, clip/span posts: share of each batch's rays trained over their whole
    # interval (uniform posts in clip mode), so surfaces the grid has not seen are still found
    # (lego without the box, one seed: 17.20 dB without, 17.79 with)
    grid_explore: float = 0.0625
    grid_warmup: int = 100  # grid sampler, clip/span posts: steps before the grid may carve rays
    grid_jitter: bool = True  # grid sampler: stratified quantile levels in training (else i/N)
    grid_floor: float = 0.1  # grid sampler: ε of the pdf's uniform floor (the collapse guard)
    sampler_bins: int = 64  # quantile sampler: M density bins along [near, far]
    # N drawn per training step from [min, max] (0: train at N); posts that serve every N only
    # (uniform, quantile, hierarchical, grid): training at fewer sections buys steps
    train_sections_min: int = 0  # N drawn per step ≥ this (0: train at N)
    train_sections_max: int = 0  # N drawn per step ≤ this (0: train at N)
    negative_penalty: float = 0.0  # weight of mean relu(−∂Φσ/∂t·δ) over the training samples
    integral_loss: bool = False  # also render the batch from Φ at the posts (rgb_integral)

    def validate(self) -> None:
        if not 1 <= self.n_sections <= 256:
            raise ConfigValueError("n_sections", "must be in 1..256")
        if not 1 <= self.samples_per_section <= 64:
            raise ConfigValueError("samples_per_section", "must be in 1..64")
        for key in ("width", "layers", "sampler_width", "sampler_layers"):
            if getattr(self, key) < 1:
                raise ConfigValueError(key, "must be ≥ 1")
        for key in ("position_bands", "orientation_bands"):
            if getattr(self, key) < 0:
                raise ConfigValueError(key, "must be ≥ 0")
        if not 0.0 <= self.min_section_width < 1.0:
            raise ConfigValueError("min_section_width", "must be in [0, 1)")
        if self.view_input == "colour" and self.shared_trunk and self.layers < 2:
            raise ConfigValueError("layers", "must be ≥ 2 (view_input: colour, shared trunk)")
        self._require_fits()
        if self.sampler_lr_scale <= 0:
            raise ConfigValueError("sampler_lr_scale", "must be > 0")
        require_float32("sampler_lr_scale", self.sampler_lr_scale * 1e-3)  # × lr, in float32
        if not 1 <= self.sampler_bins <= 1024:
            raise ConfigValueError("sampler_bins", "must be in 1..1024")
        lo, hi = self.train_sections_min, self.train_sections_max
        if (lo or hi) and not 1 <= lo <= hi <= 256:
            key = "train_sections_max" if 1 <= lo <= 256 else "train_sections_min"
            raise ConfigValueError(key, "must satisfy 1 ≤ min ≤ max ≤ 256")
        if (lo or hi) and self.use_sampler and self.sampler == "paper":
            raise ConfigValueError(
                "train_sections_min",
                "needs posts for every N (sampler: quantile, hierarchical, "
                "grid, or use_sampler: false)",
            )
        if self.negative_penalty < 0:
            raise ConfigValueError("negative_penalty", "must be ≥ 0")
        # the hierarchical sampler's settings
        if not 1 <= self.coarse_sections <= 1024:
            raise ConfigValueError("coarse_sections", "must be in 1..1024")
        if not 0.0 < self.hierarchical_floor <= 1.0:
            raise ConfigValueError("hierarchical_floor", "must be in (0, 1]")
        self._validate_grid()

    def _validate_grid(self) -> None:
        if not 2 <= self.grid_resolution <= 256:
            raise ConfigValueError("grid_resolution", "must be in 2..256")
        if not 0.0 < self.grid_fraction <= 1.0:
            raise ConfigValueError("grid_fraction", "must be in (0, 1]")
        for key in ("grid_bins", "grid_samples"):
            if not 1 <= getattr(self, key) <= 1024:
                raise ConfigValueError(key, "must be in 1..1024")
        if self.grid_every < 1:
            raise ConfigValueError("grid_every", "must be ≥ 1")
        if not 0.0 <= self.grid_decay <= 1.0:
            raise ConfigValueError("grid_decay", "must be in [0, 1]")
        if not 0.0 <= self.grid_explore <= 1.0:
            raise ConfigValueError("grid_explore", "must be in [0, 1]")
        if not 0.0 <= self.grid_threshold < 1.0:
            raise ConfigValueError("grid_threshold", "must be in [0, 1)")
        if not 0.0 < self.grid_floor <= 1.0:
            raise ConfigValueError("grid_floor", "must be in (0, 1]")
        if not 0.5 <= self.grid_span_end <= 1.0:
            raise ConfigValueError("grid_span_end", "must be in [0.5, 1]")

    def _require_fits(self) -> None:
        """The four integral networks (σ and colour, or one shared trunk) and the sampling
        network must fit in memory, as must one encoded input."""
        inputs = IN_FEATURES + 6 * self.position_bands + 12 * self.orientation_bands
        nets = 1 if self.shared_trunk else 2
        params = nets * mlp_params(inputs, self.width, self.layers, 4)
        if self.use_sampler and self.sampler in ("paper", "quantile"):
            params += mlp_params(inputs, self.sampler_width, self.sampler_layers, 64)
        if self.use_sampler and self.sampler == "grid":
            params += 2 * self.grid_resolution**3  # the grid and its pending update
        sizes = {"width": 256, "layers": 10, "position_bands": 10, "orientation_bands": 4,
                 "sampler_width": 256, "sampler_layers": 6}  # fmt: skip
        require_model_fits(self, sizes, params)


@dataclass(frozen=True)
class FieldRenderOptions(RenderOptions):
    """AutoInt's evaluation-render settings. The defaults render the field as trained."""

    n_sections: int | None = None  # sections per ray (None: as trained)
    dtype: torch.dtype | None = None  # evaluate Φ in this precision (None: as is)
    early_stop: float = 0.0  # stop a ray once its transmittance is ≤ this (0: off)
    stop_group: int = STOP_GROUP  # sections evaluated between early-stop checks
    use_sampler: bool = True  # place sections with the learned sampler where there is one


AS_TRAINED = FieldRenderOptions()


def render_options(cfg: FieldConfig, render, n_sections: int | None, sampler: bool):
    """`FieldRenderOptions` from the run config's ``render`` section (``precision``,
    ``early_stop``, ``stop_group``) at ``n_sections`` (None: as trained)."""
    return FieldRenderOptions(
        n_sections=None if n_sections in (None, cfg.n_sections) else n_sections,
        dtype=torch.float64 if render.precision == "fp64" else None,
        early_stop=render.early_stop,
        stop_group=render.stop_group,
        use_sampler=sampler,
    )


def _networks(cfg: FieldConfig) -> list[nn.Module]:
    """The integral networks: [σ, r, g, b] from one network, or [σ] and [r, g, b] apart."""
    shape = (cfg.width, cfg.layers, cfg.activation, cfg.position_bands)
    bands = cfg.orientation_bands
    colour_only = cfg.view_input == "colour" and bands > 0
    if cfg.shared_trunk:
        return [ColourViewNetwork(*shape, bands) if colour_only else FieldNetwork(4, *shape, bands)]
    return [FieldNetwork(1, *shape, 0 if colour_only else bands), FieldNetwork(3, *shape, bands)]


class RadianceField(nn.Module):
    """σ and colour integral networks plus an optional sampling network."""

    def __init__(self, cfg: FieldConfig):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        self.nets = nn.ModuleList(_networks(cfg))
        self.sampler = (
            SamplingNetwork(
                cfg.n_sections,
                cfg.sampler_width,
                cfg.sampler_layers,
                min_width=cfg.min_section_width,
                bins=cfg.sampler_bins if cfg.sampler == "quantile" else 0,
            )
            if cfg.use_sampler and cfg.sampler in ("paper", "quantile")  # the others: no network
            else None
        )
        self.density_grid = (
            DensityGrid(
                cfg.grid_resolution,
                cfg.grid_decay,
                cfg.grid_samples,
                cfg.grid_floor,
                cfg.min_section_width,
                cfg.grid_posts,
                cfg.grid_threshold,
                cfg.grid_span_end,
            )
            if self._grid
            else None
        )

    def param_groups(self, lr: float) -> list[dict]:
        """Optimiser parameter groups: the sampler gets ``lr · sampler_lr_scale`` (its posts
        learn from a weak, noisy signal); one group when the scale is 1 (older checkpoints)."""
        scale = self.cfg.sampler_lr_scale
        if self.sampler is None or scale == 1.0:
            return [{"params": list(self.parameters()), "lr": lr}]
        sampler = list(self.sampler.parameters())
        ids = {id(p) for p in sampler}
        rest = [p for p in self.parameters() if id(p) not in ids]
        return [{"params": rest, "lr": lr}, {"params": sampler, "lr": lr * scale}]

    # -- posts -------------------------------------------------------------------------------
    def posts(
        self,
        rays: Rays,
        n_sections: int | None = None,
        use_sampler: bool = True,
        generator: torch.Generator | None = None,
        jitter: bool = False,
    ) -> Tensor:
        """Section boundaries [n_rays, N+1]; ``n_sections`` overrides N: the sampler's posts where
        it serves that N (the paper's sampler: its trained N only; the quantile and hierarchical
        samplers: any N), else uniform posts; ``use_sampler=False`` takes uniform posts at every
        N. ``generator``/``jitter``: the hierarchical sampler's stratified quantiles (training)."""
        n = n_sections or self.cfg.n_sections
        if use_sampler and self._grid:
            return self.density_grid.posts(rays, n, generator, jitter and self.cfg.grid_jitter)
        if use_sampler and self._hierarchical:
            c = self.cfg
            return hierarchical_posts(
                field_phi_sigma(self, rays), rays.near, rays.far, n, c.coarse_sections,
                c.hierarchical_floor, c.min_section_width, c.density_activation, generator, jitter,
            )  # fmt: skip
        if self._uses_sampler(n_sections, use_sampler):
            return self.sampler(rays.origins, rays.directions, rays.near, rays.far, n_sections)
        return uniform_posts(rays.near, rays.far, n)

    @staticmethod
    def _inputs(rays: Rays, t: Tensor) -> Tensor:
        """Network inputs [n_rays, *s, 13] for distances ``t`` [n_rays, *s]."""
        cond = torch.cat([rays.origins, rays.directions, rays.orientation], -1)
        cond = cond.view(cond.shape[0], *([1] * (t.dim() - 1)), cond.shape[-1])
        return torch.cat([t.unsqueeze(-1), cond.expand(*t.shape, cond.shape[-1])], -1)

    def _evaluate(self, x: Tensor, grad: bool) -> Tensor:
        """[..., 13] → [..., 4] (σ, r, g, b), from Φ (grad=False) or ∂Φ/∂t (grad=True)."""
        outs = [net.grad(x, (0,)) if grad else net(x) for net in self.nets]
        return torch.cat(outs, -1) if len(outs) > 1 else outs[0]

    def _density(self, sigma: Tensor) -> Tensor:
        if self.cfg.density_activation == "relu":
            return torch.relu(sigma)
        return nn.functional.softplus(sigma)

    # -- the model contract (render/model.py) ------------------------------------------------
    def render_train(
        self, rays: Rays, background, generator: torch.Generator | None = None
    ) -> TrainOutput:
        """Training render (grad mode): ``rgb`` (and ``rgb_integral`` with ``integral_loss``)
        enter the loss, ``loss_negative_penalty`` is an extra term, ``extras["posts"]``; rays
        with an empty interval (near ≥ far, e.g. outside the scene's box) render the background
        with no network call. With ``train_sections_min``/``max`` set, N is drawn per call."""
        lo, hi = self.cfg.train_sections_min, self.cfg.train_sections_max
        n_sections = None
        if hi:  # the quantile sampler's N drawn per call from [lo, hi]
            dev = generator.device if generator is not None else "cpu"
            n_sections = int(torch.randint(lo, hi + 1, (1,), generator=generator, device=dev))
        if self._grid:
            self._grid_pass(rays)
            explore = math.ceil(self.cfg.grid_explore * len(rays))
            rays = self.density_grid.carve(rays, self.cfg.grid_warmup, explore)
        out = render_hits(self.render_grad, rays, background, generator, n_sections=n_sections)
        return train_output(out, ("rgb", "rgb_integral") if self.cfg.integral_loss else ("rgb",))

    forward = render_train  # DDP calls forward

    # -- the grid sampler's training hooks (see the trainer) ----------------------------------
    def prepare_training(self, sample: Callable[[int], Rays]) -> None:
        """A fresh run's start: the grid sampler takes its box from `BOUNDS_RAYS` training rays,
        ``sample(n)`` (the same on every rank). Other samplers draw none."""
        if self._grid:
            self.density_grid.fit_bounds(sample(BOUNDS_RAYS))

    def after_step(self, all_max: Callable[[Tensor], None] | None = None) -> None:
        """The end of an optimiser step: the grid sampler applies this step's grid passes
        (``all_max``: the in-place maximum over a data-parallel run's ranks)."""
        if self._grid:
            self.density_grid.apply_update(all_max)

    def _grid_pass(self, rays: Rays) -> None:
        """Record the exact bin densities of Φσ along the first ``grid_fraction`` of ``rays``
        (those with a non-empty interval) every ``grid_every`` steps (`render.grid`)."""
        grid, c = self.density_grid, self.cfg
        if not bool(grid.fitted):  # a model trained outside the trainer: this batch's box
            grid.fit_bounds(rays)
        if int(grid.steps) % c.grid_every:
            return
        sub = rays[: max(1, math.ceil(c.grid_fraction * len(rays)))]
        sub = sub[(sub.far > sub.near).nonzero().squeeze(-1)]
        if len(sub):
            phi_sigma = field_phi_sigma(self, sub)
            grid.record(sub, *grid_densities(phi_sigma, sub.near, sub.far, c.grid_bins))

    def render(
        self,
        rays: Rays,
        background=None,
        options: RenderOptions = AS_TRAINED,
    ) -> RenderOutput:
        """Evaluation render: integral mode (`render_integral`) with ``options`` (a
        `FieldRenderOptions`; the base `RenderOptions` renders as trained)."""
        o = _field_options(options)
        out = self.render_integral(rays, background, o)
        return RenderOutput(
            out["rgb"],
            out["depth"],
            out["acc"],
            out["negative_sections"],
            int(out["evals_per_ray"]),
            out["evals_per_ray_actual"],
            o.n_sections or self.cfg.n_sections,
            self._uses_sampler(o.n_sections, o.use_sampler),
        )

    def flops_per_ray(self, options: RenderOptions = AS_TRAINED) -> float:
        """Matmul FLOPs per ray of `render` with ``options``: every integral network at the
        N+1 posts, plus the sampling network once when it places the posts. In float32
        inference the orientation columns of the first layer run once per ray and group of
        posts, not once per post (`FieldNetwork.phi_inference`)."""
        options = _field_options(options)
        n = options.n_sections or self.cfg.n_sections
        per_post = sum(linear_flops(net) for net in self.nets)
        total = (n + 1) * per_post
        if options.dtype is None and self.cfg.orientation_bands > 0:
            group = max(1, min(options.stop_group, n)) if options.early_stop > 0 else n
            orient = sum(getattr(net, "orientation_flops", 0) for net in self.nets)
            total -= orient * ((n + 1) - -(-n // group))
        uses = self._uses_sampler(options.n_sections, options.use_sampler)
        if uses and self._grid:  # grid lookups only: no matmul
            return float(total)
        if uses and self._hierarchical:  # the coarse pass: the density network at N_c + 1 posts
            return float(total + (self.cfg.coarse_sections + 1) * linear_flops(self.nets[0]))
        return float(total + (linear_flops(self.sampler) if uses else 0))

    # -- training: grad networks sampled inside sections --------------------------------------
    def render_grad(
        self,
        rays: Rays,
        background=None,
        generator: torch.Generator | None = None,
        jitter: bool = True,
        samples_per_section: int | None = None,
        n_sections: int | None = None,
    ) -> dict[str, Tensor]:
        """Render with the grad networks (the training path, supplement Eq. 8–12 and 15).

        Per section: mean of K stratified samples of σ̃ and c̃, then σ̄ = relu(mean σ̃),
        c̄ = sigmoid(mean c̃), τ = σ̄·δ with δ the exact section length from the posts.
        Returns rgb [n_rays, 3], acc [n_rays], depth [n_rays], posts [n_rays, N+1]; with
        ``integral_loss`` also rgb_integral [n_rays, 3] (the integral render of the same rays,
        a loss output); with ``negative_penalty`` > 0 ``loss_negative_penalty`` (0-dim, weighted).
        """
        k = samples_per_section or self.cfg.samples_per_section
        posts = self.posts(rays, n_sections, generator=generator, jitter=jitter)
        t = stratified_samples(posts, k, generator, jitter)  # [n_rays, N, K]
        samples = self._evaluate(self._inputs(rays, t), grad=True)  # [n_rays, N, K, 4]
        mean = samples.mean(-2)  # [n_rays, N, 4]
        delta = posts[:, 1:] - posts[:, :-1]
        tau = self._density(mean[..., 0]) * delta
        w, t_end = weights_from_optical_depth(tau)
        out = composite(
            w, torch.sigmoid(mean[..., 1:]), t_end, background, 0.5 * (posts[:, 1:] + posts[:, :-1])
        )
        out["posts"] = posts
        if self.cfg.negative_penalty > 0:
            # the optical depth a negative ∂Φσ/∂t sample would contribute: what makes ΔΦσ < 0
            negative = torch.relu(-samples[..., 0] * delta.unsqueeze(-1))  # [n_rays, N, K]
            penalty = negative.sum() / max(negative.numel(), 1)  # 0 for an empty batch
            out["loss_negative_penalty"] = self.cfg.negative_penalty * penalty  # an extra term
        if self.cfg.integral_loss:
            integral = self._integral(rays, background, FieldRenderOptions(n_sections))
            out["rgb_integral"] = integral["rgb"]
        return out

    # -- rendering: integral networks at the posts only ---------------------------------------
    def render_integral(
        self,
        rays: Rays,
        background=None,
        options: FieldRenderOptions = AS_TRAINED,
    ) -> dict[str, Tensor]:
        """Render with the integral networks: Φ at the N+1 posts, sections by ΔΦ.

        The optical depth of a section is ΔΦσ itself (relu-clamped; the number of negative
        ΔΦσ is returned as ``negative_sections``); its colour is sigmoid(ΔΦc/δ). With
        ``options`` (`FieldRenderOptions`): ``n_sections`` overrides N; ``dtype`` evaluates Φ in
        another precision (float64 removes the cancellation in ΔΦ).

        Early termination (``early_stop`` > 0): the posts are evaluated ``stop_group`` sections
        at a time and composited progressively; a ray whose transmittance T fell to
        ``early_stop`` or below gets no further evaluations and only the background for the
        rest. Its colour error is ≤ T < early_stop per channel (the skipped sections and the
        background share the remaining T and all colours lie in [0, 1]). Rays with an empty
        interval (near ≥ far) render the background with no network call. ``use_sampler``
        False: uniform posts even at the trained N.

        Returns rgb [n_rays, 3], acc [n_rays], depth [n_rays], posts [n_rays, N+1],
        negative_sections, evals_per_ray (nominal: (N+1)·nets, plus 1 for the sampling network
        or N_c + 1 for the hierarchical coarse pass; the grid sampler's lookups are none) and
        evals_per_ray_actual (the mean over the rays of the evaluations made).

        Example::

            out = field.render_integral(rays, torch.ones(3), FieldRenderOptions(early_stop=1e-4))
            out["evals_per_ray"], out["evals_per_ray_actual"]  # tensor(67), tensor(41.3)
        """
        o = options
        if self._grid and o.use_sampler:
            rays = self.density_grid.carve(rays, self.cfg.grid_warmup)
        out = render_hits(self._integral, rays, background, o)
        out["evals_per_ray"] = torch.tensor(
            (1 + (o.n_sections or self.cfg.n_sections)) * len(self.nets)
            + self._sampler_evals(o.n_sections, o.use_sampler)
        )
        return out

    def _uses_sampler(self, n_sections: int | None, use_sampler: bool = True) -> bool:
        """Whether the posts at ``n_sections`` (None: the trained N) come from the sampler."""
        if use_sampler and (self._hierarchical or self._grid):
            return True
        return use_sampler and self.sampler is not None and self.sampler.serves(n_sections)

    @property
    def _hierarchical(self) -> bool:
        return self.cfg.use_sampler and self.cfg.sampler == "hierarchical"

    @property
    def _grid(self) -> bool:
        return self.cfg.use_sampler and self.cfg.sampler == "grid"

    def _sampler_evals(self, n_sections: int | None, use_sampler: bool = True) -> int:
        """Network evaluations per ray that place the posts: the sampling network once, the
        hierarchical sampler's coarse pass N_c + 1 (the density network), the grid sampler and
        uniform posts 0 (grid lookups are no network evaluation)."""
        if self._grid or not self._uses_sampler(n_sections, use_sampler):
            return 0
        return self.cfg.coarse_sections + 1 if self._hierarchical else 1

    def _phi(self, rays: Rays, t: Tensor, dtype: torch.dtype | None) -> Tensor:
        """Φ at distances t [n_rays, P] → [n_rays, P, 4] (σ, r, g, b).

        Outside autograd this is the inference path: `torch.inference_mode` and the engine's
        plain-tensor primal pass (fused Linear+activation kernels on CPU).
        """
        from ..engine import evaluate

        if torch.is_grad_enabled():
            return self._evaluate(self._inputs(rays, t), grad=False)
        with torch.inference_mode():
            x = self._inputs(rays, t)
            if dtype is not None:
                return torch.cat([evaluate(net, x, dtype) for net in self.nets], -1)
            outs = [phi_inference(net, x) for net in self.nets]
            return torch.cat(outs, -1) if len(outs) > 1 else outs[0]

    def _integral(self, rays: Rays, background, options: FieldRenderOptions):
        n_sections, dtype, use_sampler = options.n_sections, options.dtype, options.use_sampler
        early_stop, stop_group = options.early_stop, options.stop_group
        posts = self.posts(rays, n_sections, use_sampler)  # [n, N+1]
        n, n_sec = posts.shape
        n_sec -= 1
        group = max(1, min(stop_group, n_sec)) if early_stop > 0 else n_sec
        color = posts.new_zeros(n, 3)
        acc, depth_sum, log_t = posts.new_zeros(n), posts.new_zeros(n), posts.new_zeros(n)
        active = torch.arange(n, device=posts.device)
        phi_prev, negatives = None, 0
        evals = n * self._sampler_evals(n_sections, use_sampler)  # placing the posts
        for s in range(0, n_sec, group):
            e = min(s + group, n_sec)
            sub, p = rays[active], posts[active, s : e + 1]  # p: [m, g+1]
            if phi_prev is None:
                phi = self._phi(sub, p, dtype)
            else:
                phi = torch.cat([phi_prev.unsqueeze(1), self._phi(sub, p[:, 1:], dtype)], 1)
            evals += (phi.shape[1] - (phi_prev is not None)) * len(active) * len(self.nets)
            dphi = (phi[:, 1:] - phi[:, :-1]).to(posts.dtype)
            delta = p[:, 1:] - p[:, :-1]
            if self.cfg.density_activation == "relu":
                tau = torch.relu(dphi[..., 0])
            else:
                tau = nn.functional.softplus(safe_divide(dphi[..., 0], delta)) * delta
            negatives = negatives + (dphi[..., 0] < 0).sum()
            w, _ = weights_from_optical_depth(tau)
            w = w * torch.exp(log_t[active]).unsqueeze(-1)  # [m, g]
            rgb = torch.sigmoid(safe_divide(dphi[..., 1:], delta.unsqueeze(-1)))
            color = color.index_add(0, active, (w.unsqueeze(-1) * rgb).sum(-2))
            acc = acc.index_add(0, active, w.sum(-1))
            depth_sum = depth_sum.index_add(0, active, (w * 0.5 * (p[:, 1:] + p[:, :-1])).sum(-1))
            log_t = log_t.index_add(0, active, -tau.sum(-1))
            keep = torch.exp(log_t[active]) > early_stop
            active, phi_prev = active[keep], phi[keep, -1]
            if not len(active):
                break
        return {
            "rgb": add_background(color, torch.exp(log_t), background),
            "acc": acc,
            "depth": depth_sum / acc.clamp_min(1e-10),
            "posts": posts,
            "negative_sections": torch.as_tensor(negatives),
            "evals_per_ray_actual": torch.tensor(evals / max(n, 1)),
        }


def _field_options(options: RenderOptions) -> FieldRenderOptions:
    """``options`` as `FieldRenderOptions` (the base class: as trained); another model's
    settings are a ``ValueError`` naming them."""
    if isinstance(options, FieldRenderOptions):
        return options
    asked = unsupported(options, RenderOptions)
    if asked:
        raise ValueError(f"AutoInt renders have no {', '.join(asked)} option")
    return AS_TRAINED


AUTOINT = ModelSpec(
    "autoint",
    "AutoInt",
    FieldConfig,
    RadianceField,
    section="field",  # the historical key of existing configs and run folders
    render_options=render_options,
    sections=lambda f: Sections(
        f.n_sections, f.use_sampler, f.sampler in ("quantile", "hierarchical", "grid")
    ),
    summary=lambda f, n: f"AutoInt N={n or f.n_sections}",
    flop_width=lambda f: f.width,
    table_methods=lambda: {
        f"autoint{n}": ("model=autoint", f"field.n_sections={n}") for n in (8, 16, 32)
    },
)
