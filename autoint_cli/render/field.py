"""The AutoInt radiance field: integral networks for density and colour along rays.

Input of the integral networks, per point: ``[t, o (3), d (3), ω (6)]`` (13 features), where
``x = o + t·d`` is encoded with a normalised positional encoding (10 bands → 63 features) and the
ray-orientation code ω with 4 bands (→ 54), 117 features in all as in the paper. Only ``t`` is
integrated; o, d and ω are conditioning inputs with no derivative streams. The networks' layouts
are in `render.field_networks`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from dataclasses import field as _field
from typing import Literal

import torch
from torch import Tensor, nn

from ..budget import mlp_params, require_model_fits
from ..config import ConfigValueError
from ..engine import evaluate
from ..rays import Rays
from .aabb import render_hits
from .compositing import add_background, composite, safe_divide, weights_from_optical_depth
from .field_networks import (
    IN_FEATURES,
    ColourViewNetwork,
    FieldNetwork,
    density_inference,
    phi_inference,
)
from .model import RenderOptions, RenderOutput, TrainOutput, linear_flops, train_output, unsupported
from .samplers import (
    RaySamples,
    Sampler,
    SamplerConfig,
    build_sampler,
    sampler_spec,
    uniform_samples,
)
from .samplers.base import AllMax, RaySampleFn, param_groups
from .samplers.hierarchical import optical_depth
from .samplers.network import PaperConfig
from .sampling import stratified_samples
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
    density_activation: Literal["relu", "softplus"] = "relu"  # relu (the paper), per section
    # N drawn per training step from [min, max] (0: train at N); a sampler that serves every N
    # only (not the paper's): training at fewer sections buys steps
    train_sections_min: int = 0  # N drawn per step ≥ this (0: train at N)
    train_sections_max: int = 0  # N drawn per step ≤ this (0: train at N)
    negative_penalty: float = 0.0  # weight of mean relu(−∂Φσ/∂t·δ) over the training samples
    integral_loss: bool = False  # also render the batch from Φ at the posts (rgb_integral)
    # where the posts go: sampler.kind picks a registered sampler, the other keys are its
    # settings (default: the paper's sampling network)
    sampler: PaperConfig = _field(default_factory=PaperConfig)

    def validate(self) -> None:
        if not 1 <= self.n_sections <= 256:
            raise ConfigValueError("n_sections", "must be in 1..256")
        if not 1 <= self.samples_per_section <= 64:
            raise ConfigValueError("samples_per_section", "must be in 1..64")
        for key in ("width", "layers"):
            if getattr(self, key) < 1:
                raise ConfigValueError(key, "must be ≥ 1")
        for key in ("position_bands", "orientation_bands"):
            if getattr(self, key) < 0:
                raise ConfigValueError(key, "must be ≥ 0")
        if self.view_input == "colour" and self.shared_trunk and self.layers < 2:
            raise ConfigValueError("layers", "must be ≥ 2 (view_input: colour, shared trunk)")
        self._require_fits()
        lo, hi = self.train_sections_min, self.train_sections_max
        if (lo or hi) and not 1 <= lo <= hi <= 256:
            key = "train_sections_max" if 1 <= lo <= 256 else "train_sections_min"
            raise ConfigValueError(key, "must satisfy 1 ≤ min ≤ max ≤ 256")
        if self.negative_penalty < 0:
            raise ConfigValueError("negative_penalty", "must be ≥ 0")
        check_sampler(self, self.sampler)

    def _require_fits(self) -> None:
        """The four integral networks (σ and colour, or one shared trunk) must fit in memory."""
        inputs = IN_FEATURES + 6 * self.position_bands + 12 * self.orientation_bands
        nets = 1 if self.shared_trunk else 2
        params = nets * mlp_params(inputs, self.width, self.layers, 4)
        sizes = {"width": 256, "layers": 10, "position_bands": 10, "orientation_bands": 4}
        require_model_fits(self, sizes, params)


def check_sampler(cfg: FieldConfig, sampler: SamplerConfig) -> None:
    """Settings of the field that its sampler must agree with (`ModelSpec.check`)."""
    if (cfg.train_sections_min or cfg.train_sections_max) and not sampler_spec(sampler.kind).any_n:
        raise ConfigValueError(
            "train_sections_min",
            f"needs posts for every N (sampler.kind {sampler.kind!r} serves its N only)",
        )


@dataclass
class FieldRenderConfig:
    """AutoInt's keys of the run config's ``render:`` section (`ModelSpec.render_config`)."""

    precision: Literal["fp32", "fp64"] = "fp32"  # AutoInt: evaluation of Φ at the posts
    early_stop: float = 1e-4  # AutoInt: stop a ray once its transmittance is ≤ this (0: off)
    stop_group: int = STOP_GROUP  # AutoInt: sections evaluated between early-stop checks

    def validate(self) -> None:
        if not 0.0 <= self.early_stop < 1.0:
            raise ConfigValueError("early_stop", "must be in [0, 1)")
        if self.stop_group < 1:
            raise ConfigValueError("stop_group", "must be ≥ 1")


@dataclass(frozen=True)
class FieldRenderOptions(RenderOptions):
    """AutoInt's evaluation-render settings. The defaults render the field as trained."""

    n_sections: int | None = None  # sections per ray (None: as trained)
    dtype: torch.dtype | None = None  # evaluate Φ in this precision (None: as is)
    early_stop: float = 0.0  # stop a ray once its transmittance is ≤ this (0: off)
    stop_group: int = STOP_GROUP  # sections evaluated between early-stop checks
    use_sampler: bool = True  # place sections with the learned sampler where there is one
    #: place them with this sampler instead of the run's: one that works untrained
    #: (`Sampler.untrained`, e.g. hierarchical; `untrained_sampler`)
    sampler: Sampler | None = None


AS_TRAINED = FieldRenderOptions()


def render_options(cfg: FieldConfig, render: FieldRenderConfig, n_sections: int | None, sampler):
    """`FieldRenderOptions` from the run config's ``render`` section (its `FieldRenderConfig`
    keys ``precision``, ``early_stop``, ``stop_group``) at ``n_sections`` (None: as trained)."""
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
    """σ and colour integral networks plus the sampler that places their posts (`samplers`;
    default: the paper's sampling network).

    Example::

        field = RadianceField(FieldConfig(n_sections=8, sampler=GridConfig(resolution=16)))
        field.render(rays, torch.ones(3)).rgb  # [n_rays, 3]
    """

    def __init__(self, cfg: FieldConfig):
        super().__init__()
        cfg.validate()
        cfg.sampler.validate()
        self.cfg = cfg
        self.nets = nn.ModuleList(_networks(cfg))
        self.sampler = build_sampler(cfg.sampler, cfg.n_sections)

    def param_groups(self, lr: float) -> list[dict]:
        """Optimiser parameter groups: the sampler's at ``lr · lr_scale`` (`param_groups`)."""
        return param_groups(self, self.sampler, lr)

    # -- samples -----------------------------------------------------------------------------
    def samples(
        self,
        rays: Rays,
        n_sections: int | None = None,
        use_sampler: bool = True,
        generator: torch.Generator | None = None,
        train: bool = False,
        sampler: Sampler | None = None,
    ) -> RaySamples:
        """Posts [n_rays, N+1] (``n_sections`` overrides N): the sampler's where it serves that
        N (the paper's: its trained N only), else uniform; ``use_sampler=False`` takes uniform
        posts at every N. ``generator``/``train``: a sampler's stratified training draws.
        ``sampler``: this one instead of the run's (`FieldRenderOptions.sampler`)."""
        placer = self._placer(sampler)
        if use_sampler and placer.serves(n_sections):
            return placer.sample(rays, n_sections, self.probe, generator, train)
        return uniform_samples(rays, n_sections or self.cfg.n_sections)

    def posts(
        self,
        rays: Rays,
        n_sections: int | None = None,
        use_sampler: bool = True,
        sampler: Sampler | None = None,
    ) -> Tensor:
        """The rendering posts [n_rays, N+1] (`samples` without training draws)."""
        return self.samples(rays, n_sections, use_sampler, sampler=sampler).t

    def probe(self, rays: Rays, t: Tensor) -> Tensor:
        """The sampler's look at the field: τ [n_rays, P−1] of the intervals between the
        distances ``t`` [n_rays, P], from Φσ by the inference primal path (the density network
        only, no jets, `torch.inference_mode`), as the integral render takes it."""
        with torch.no_grad():
            phi = field_phi_sigma(self, rays)(t).to(t.dtype)
            return optical_depth(phi, t, self.cfg.density_activation)

    # -- inspection (e.g. the viewer's ray inspector) ---------------------------------------
    def density_along(self, rays: Rays, t: Tensor) -> Tensor:
        """The grad network's density σ (after the density activation) at distances ``t``
        [n_rays, S] → [n_rays, S]: what training fits, wherever the caller samples it."""
        with torch.enable_grad():  # the grad network is Φ's derivative in t
            sigma = self._evaluate(self._inputs(rays, t), grad=True)[..., 0]
        return self._density(sigma.detach())

    def section_weights(self, rays: Rays, posts: Tensor) -> Tensor:
        """The integral render's weight T·(1 − e^−τ) of each section between ``posts``
        [n_rays, N+1] → [n_rays, N], τ from ΔΦσ (`optical_depth`) in float64."""
        phi = self._phi(rays, posts, None)[..., 0].double()
        w, _ = weights_from_optical_depth(
            optical_depth(phi, posts.double(), self.cfg.density_activation)
        )
        return w.float()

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
        self.sampler.observe(rays, self.probe)  # e.g. the grid sampler's pass
        rays = self.sampler.narrow(rays, train=True)
        out = render_hits(self.render_grad, rays, background, generator, n_sections=n_sections)
        return train_output(out, ("rgb", "rgb_integral") if self.cfg.integral_loss else ("rgb",))

    forward = render_train  # DDP calls forward

    # -- the sampler's training hooks (see the trainer) -------------------------------------
    def prepare_training(self, sample: RaySampleFn) -> None:
        """A fresh run's start: the sampler may draw ``sample(n)`` training rays (the grid: its
        box; the same on every rank). The others draw none."""
        self.sampler.prepare_training(sample)

    def after_step(self, all_max: AllMax | None = None) -> None:
        """The end of an optimiser step: the sampler's update (the grid: this step's passes;
        ``all_max``: the in-place maximum over a data-parallel run's ranks)."""
        self.sampler.after_step(all_max)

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
        keep = o.keep_samples
        return RenderOutput(
            out["rgb"],
            out["depth"],
            out["acc"],
            int(out["evals_per_ray"]),
            out["evals_per_ray_actual"],
            totals={"negative_sections": out["negative_sections"]},
            settings={
                "n_sections": o.n_sections or self.cfg.n_sections,
                "sampler": self._uses_sampler(o.n_sections, o.use_sampler, o.sampler),
            },
            samples=out["posts"] if keep else None,
            weights=out["weights"] if keep else None,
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
        if not self._uses_sampler(options.n_sections, options.use_sampler, options.sampler):
            return float(total)
        # the sampler's own network, and its probe points (the density network each)
        placer = self._placer(options.sampler)
        return float(total + placer.flops_per_ray(n, linear_flops(self.nets[0])))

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
        posts = self.samples(rays, n_sections, generator=generator, train=jitter).t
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
        negative_sections, evals_per_ray (nominal: (N+1)·nets plus what the sampler adds, its
        `Sampler.evals_per_ray`) and evals_per_ray_actual (the mean over the rays of the
        evaluations made); with ``keep_samples`` also weights [n_rays, N].

        Example::

            out = field.render_integral(rays, torch.ones(3), FieldRenderOptions(early_stop=1e-4))
            out["evals_per_ray"], out["evals_per_ray_actual"]  # tensor(67), tensor(41.3)
        """
        o = options
        placer = self._placer(o.sampler)
        if o.use_sampler:
            rays = placer.narrow(rays)  # e.g. the grid's empty rays: no network call
        out = render_hits(self._integral, rays, background, o)
        n = o.n_sections or self.cfg.n_sections
        uses = self._uses_sampler(o.n_sections, o.use_sampler, o.sampler)
        posts = placer.points(n) if uses else n + 1
        evals = posts * len(self.nets) + self._sampler_evals(n, uses, placer)
        out["evals_per_ray"] = torch.tensor(evals)
        return out

    def _uses_sampler(
        self, n_sections: int | None, use_sampler: bool = True, sampler: Sampler | None = None
    ) -> bool:
        """Whether a sampler that follows the scene (``sampler``, else the run's) places the
        posts at ``n_sections``."""
        placer = self._placer(sampler)
        return use_sampler and placer.places and placer.serves(n_sections)

    def _sampler_evals(self, n: int, uses: bool, sampler: Sampler | None = None) -> int:
        """Network evaluations per ray that place the posts: the sampling network once, the
        hierarchical sampler's coarse pass N_c + 1 (the density network), the grid sampler and
        uniform posts 0 (grid lookups are no network evaluation)."""
        return self._placer(sampler).evals_per_ray(n) if uses else 0

    def _placer(self, sampler: Sampler | None) -> Sampler:
        """The sampler that places the posts: ``sampler`` (`FieldRenderOptions.sampler`), else
        the run's."""
        return self.sampler if sampler is None else sampler

    def _phi(self, rays: Rays, t: Tensor, dtype: torch.dtype | None) -> Tensor:
        """Φ at distances t [n_rays, P] → [n_rays, P, 4] (σ, r, g, b).

        Outside autograd this is the inference path: `torch.inference_mode` and the engine's
        plain-tensor primal pass (fused Linear+activation kernels on CPU).
        """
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
        posts = self.posts(rays, n_sections, use_sampler, options.sampler)  # [n, N+1]
        n, n_sec = posts.shape
        n_sec -= 1
        group = max(1, min(stop_group, n_sec)) if early_stop > 0 else n_sec
        color = posts.new_zeros(n, 3)
        acc, depth_sum, log_t = posts.new_zeros(n), posts.new_zeros(n), posts.new_zeros(n)
        # the section weights, kept on request (skipped sections, early stop: 0)
        weights = posts.new_zeros(n, n_sec) if options.keep_samples else None
        active = torch.arange(n, device=posts.device)
        phi_prev, negatives = None, 0
        uses = self._uses_sampler(n_sections, use_sampler, options.sampler)
        evals = n * self._sampler_evals(n_sections or self.cfg.n_sections, uses, options.sampler)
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
            if weights is not None:
                weights[active, s:e] = w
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
            **({"weights": weights} if weights is not None else {}),
            "negative_sections": torch.as_tensor(negatives),
            "evals_per_ray_actual": torch.tensor(evals / max(n, 1)),
        }


def field_phi_sigma(field: RadianceField, rays: Rays) -> Callable[[Tensor], Tensor]:
    """Φσ of ``field`` along ``rays``, t [n_rays, P] → [n_rays, P], by the inference primal
    path: the density network only (the shared trunk's first output; with a colour head, the
    trunk and σ head only), no jets, `torch.inference_mode`."""
    net = field.nets[0]  # σ first in both layouts (separate nets: [σ], [r, g, b])

    def phi_sigma(t: Tensor) -> Tensor:
        with torch.inference_mode():
            return density_inference(net, field._inputs(rays, t))  # [n_rays, P, 13] in

    return phi_sigma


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
    render_config=FieldRenderConfig,
    render_options=render_options,
    sections=lambda f: Sections(f.n_sections),
    summary=lambda f, n: f"AutoInt N={n or f.n_sections}",
    flop_width=lambda f: f.width,
    table_methods=lambda: {
        f"autoint{n}": ("model=autoint", f"field.n_sections={n}") for n in (8, 16, 32)
    },
)
