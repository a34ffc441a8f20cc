"""The run configuration: what `autoint train` reads from YAML and saves in the run folder."""

from __future__ import annotations

import dataclasses
import functools
import os
from dataclasses import dataclass
from dataclasses import field as _field
from typing import Literal

from ..budget import require_fits, require_float32
from ..config import ConfigValueError, describe_fields
from ..data import format_names
from ..render.registry import ModelSpec, model_names, model_spec, model_specs
from ..render.samplers import sampler_specs
from .legacy import translate

MAX_THREADS_PER_CORE = 4  # more CPU threads than this per core only adds overhead
MAX_LR = 1e37  # 10 × lr (Adam's first step) within float32's range
MAX_FPS = 240  # frame rates video encoders (libx264 in MP4) accept
ZERO_MEANS = {"threads": "torch's default", "val_every": "never", "lr_decay_steps": "the whole run"}
AABB_MODES = ("scene", "estimate")


@dataclass
class DataConfig:
    path: str = "builtin"  # scene folder, or 'builtin' for the procedural scene
    format: str = "auto"  # auto, or a registered format: blender, llff, transforms, deepvoxels
    factor: int = 1  # image downscale factor (Blender 800 → 100 is 8; LLFF 8 is 504×378)
    background: Literal["white", "black", "none"] = "white"  # Blender compositing
    val_views: int = 1  # validation views rendered at each validation step
    builtin_size: int = 48  # built-in scene: image size in pixels
    builtin_views: int = 24  # built-in scene: number of training views
    # Clip rays to a box (Blender-style scenes): [[xmin, ymin, zmin], [xmax, ymax, zmax]],
    # 'scene' (the box the dataset records), 'estimate' (carved from the training alpha), or
    # null (no clipping). Rays that miss the box get the background with no network call.
    aabb: str | list[list[float]] | None = None  # the scene's box: list, scene, estimate or null
    # Ray bounds in scene units (null: the format's: Blender 2 and 6, transforms.json its own
    # near/far or 2 and 6, LLFF 0.9·min and max of its depth bounds without NDC; NDC: none).
    near: float | None = None  # ray near bound (null: the format's default)
    far: float | None = None  # ray far bound (null: the format's default)
    ndc: bool | None = None  # LLFF: rays in NDC (null: yes, unless spherify)
    spherify: bool | None = None  # LLFF: 360° capture, poses centred on a sphere (null: no)
    holdout_every: int = 8  # LLFF / transforms.json: every k-th view is a test view (0: none)

    def validate(self) -> None:
        if not str(self.path).strip():
            raise ConfigValueError("path", "empty: give the scene folder, or builtin")
        if self.format != "auto" and self.format not in format_names():
            raise ConfigValueError("format", f"must be auto or one of {', '.join(format_names())}")
        if self.factor < 1:
            raise ConfigValueError("factor", "must be ≥ 1")
        if self.holdout_every < 0:
            raise ConfigValueError("holdout_every", "must be ≥ 0 (0: no test views)")
        for key in ("near", "far"):
            if getattr(self, key) is not None and getattr(self, key) < 0:
                raise ConfigValueError(key, "must be ≥ 0")
        if self.near is not None and self.far is not None and self.far <= self.near:
            raise ConfigValueError("far", f"must be greater than data.near ({self.near:g})")
        if self.ndc and self.spherify:
            raise ConfigValueError("ndc", "cannot be true with data.spherify (no forward axis)")
        for key in ("val_views", "builtin_views"):
            if getattr(self, key) < 1:
                raise ConfigValueError(key, "must be ≥ 1")
        if self.builtin_size < 8:
            raise ConfigValueError("builtin_size", "must be ≥ 8 pixels")
        # the built-in scene's images (float32 RGBA) and its rays (6 floats per pixel)
        pixels = self.builtin_size**2
        require_fits("builtin_size", self.builtin_size, pixels * 40 * 2, "two views")
        require_fits(
            "builtin_views", self.builtin_views, pixels * 40 * self.builtin_views, "the images"
        )
        if isinstance(self.aabb, str) and self.aabb not in AABB_MODES:
            raise ConfigValueError(
                "aabb", "must be a box [[x, y, z], [x, y, z]], scene or estimate"
            )
        if isinstance(self.aabb, list):
            if len(self.aabb) != 2 or any(len(c) != 3 for c in self.aabb):
                raise ConfigValueError("aabb", "must be [[xmin, ymin, zmin], [xmax, ymax, zmax]]")
            if any(lo >= hi for lo, hi in zip(*self.aabb, strict=True)):
                raise ConfigValueError("aabb", "min corner must be below max corner on every axis")


@dataclass
class TrainConfig:
    steps: int = 2000  # optimisation steps
    rays_per_step: int = 1024  # rays per step (Blender: 4096 in the paper)
    chunk: int = 1024  # rays per forward/backward pass; gradients accumulate over chunks
    lr: float = 5e-4  # Adam learning rate
    lr_decay_gamma: float = 0.1  # learning rate multiplier reached after lr_decay_steps
    lr_decay_steps: int = 0  # exponential decay horizon (0: the whole run)
    seed: int = 0  # seeds weights, ray sampling and stratified samples
    # fp16 adds loss scaling, for GPUs without bf16
    precision: Literal["fp32", "bf16", "fp16"] = "fp32"  # autocast for the grad networks
    fused_kernels: bool = False  # torch.compile-fused jet kernels (seconds to compile once)
    threads: int = 0  # CPU threads for torch (0: torch's default; 1 is fastest on a busy CPU)
    log_every: int = 25  # steps between progress updates and log.csv rows
    # log.csv and loss.png always; tensorboard / wandb: also to that (when installed)
    logger: Literal["csv", "tensorboard", "wandb"] = "csv"
    val_every: int = 500  # steps between validation renders (integral mode); 0: never
    ckpt_every: int = 500  # steps between checkpoints (and one at the end)
    keep_checkpoints: int = 3  # newest checkpoints kept
    max_minutes: float = 0.0  # stop (and checkpoint) after this much training time; 0: off
    # wall: elapsed time; cpu: this process's CPU time
    clock: Literal["wall", "cpu"] = "wall"  # what max_minutes counts
    # with max_minutes: a snapshot of the weights at every 1/snapshots of the budget
    # (snapshots/), for time-to-quality curves; writing one is not charged to the budget
    snapshots: int = 0
    # Blender scenes (alpha masks): each training pixel over a random colour per ray instead
    # of data.background, so density that background hides is trained away (eval keeps it)
    random_background: bool = False

    def validate(self) -> None:
        for key in ("steps", "rays_per_step", "chunk", "log_every", "ckpt_every"):
            if getattr(self, key) < 1:
                raise ConfigValueError(key, "must be ≥ 1")
        if self.keep_checkpoints < 1:
            raise ConfigValueError("keep_checkpoints", "must be ≥ 1 (the newest is always kept)")
        for key in ("threads", "val_every", "lr_decay_steps"):
            if getattr(self, key) < 0:
                raise ConfigValueError(key, "must be ≥ 0 (0: " + ZERO_MEANS[key] + ")")
        if self.lr <= 0:
            raise ConfigValueError("lr", "must be > 0")
        require_float32("lr", self.lr)
        if self.lr > MAX_LR:  # Adam's first step is lr / (1 − β1) = 10 lr: it must stay finite
            raise ConfigValueError("lr", f"{self.lr:g} overflows Adam's first step (≤ {MAX_LR:g})")
        if self.threads > MAX_THREADS_PER_CORE * (os.cpu_count() or 1):
            raise ConfigValueError(
                "threads",
                f"must be ≤ {MAX_THREADS_PER_CORE * (os.cpu_count() or 1)} "
                f"({MAX_THREADS_PER_CORE} per CPU core; this machine has {os.cpu_count()})",
            )
        if not 0 <= self.seed <= 2**63 - 1:
            raise ConfigValueError("seed", "must be in 0..2**63-1")
        # a step's ray batch (origins, directions, colours: 9 float32 each) and one chunk's
        # activations (at least 64 KiB per ray: 64 samples × 256 wide × 4 bytes)
        require_fits("rays_per_step", self.rays_per_step, self.rays_per_step * 36, "the rays")
        require_fits("chunk", self.chunk, min(self.chunk, self.rays_per_step) * 2**16, "one chunk")
        if not 0 < self.lr_decay_gamma <= 1:
            raise ConfigValueError("lr_decay_gamma", "must be in (0, 1]")
        if self.max_minutes < 0:
            raise ConfigValueError("max_minutes", "must be ≥ 0")
        if not 0 <= self.snapshots <= 100:
            raise ConfigValueError("snapshots", "must be in 0..100")


@dataclass
class RenderConfig:
    """The ``render:`` keys every run has; a model's own (`ModelSpec.render_config`, AutoInt's
    precision and early termination) join them in its runs (`render_config_type`)."""

    chunk: int = 8192  # rays per integral-mode rendering pass
    fps: int = 30  # frame rate of rendered videos

    def validate(self) -> None:
        for key in ("chunk", "fps"):
            if getattr(self, key) < 1:
                raise ConfigValueError(key, "must be ≥ 1")
        if self.fps > MAX_FPS:
            raise ConfigValueError("fps", f"must be ≤ {MAX_FPS} (video encoders refuse more)")


DEFAULT_MODEL = "autoint"


@dataclass
class RunConfig:
    """A run: the settings every run has, plus the chosen model's section (with its
    ``sampler:`` subsection for a model that takes a sampler: `render.samplers`).

    ``RunConfig`` itself is the schema the loader starts from; it resolves to
    ``run_config_type(model)``, the subclass with the model's section (`ModelSpec.key`, typed by
    `ModelSpec.config`) as its last field. Another registered model's
    section (a run folder saved when every run carried all of them, or ``--set nerf.width=64``
    on an AutoInt run) is ignored; old spellings are translated first (`legacy`).
    ``RunConfig(model=...)`` builds that subclass's defaults."""

    name: str = "run"  # run folder name under runs/
    model: str = DEFAULT_MODEL  # the model (its settings: the section named after it, below)
    device: str = "auto"  # auto, cpu, cuda, cuda:k or mps
    data: DataConfig = _field(default_factory=DataConfig)  # the scene
    train: TrainConfig = _field(default_factory=TrainConfig)  # optimisation
    render: RenderConfig = _field(default_factory=RenderConfig)  # integral-mode rendering

    def __new__(cls, *args, **kwargs):
        if cls is RunConfig:  # the base: the chosen model's subclass
            cls = run_config_type(model_spec(kwargs.get("model", DEFAULT_MODEL)))
        return super().__new__(cls)

    @classmethod
    def resolve_config(cls, data: dict) -> tuple[type, dict]:
        """(the run config type of ``data``'s ``model:``, ``data`` without other models'
        sections): the config loader's hook (`autoint_cli.config`)."""
        name = data.get("model", DEFAULT_MODEL)
        if not isinstance(name, str) or name not in model_names():
            raise ConfigValueError("model", f"must be one of {', '.join(model_names())}")
        spec = model_spec(name)
        data = translate(data)
        others = {s.key for s in model_specs() if s.key and s.key != spec.key}
        data = {k: v for k, v in data.items() if k not in others}
        if isinstance(data.get("render"), dict):  # other models' render keys: ignored
            own = {f.name for f in dataclasses.fields(render_config_type(spec))}
            theirs = {
                f.name
                for s in model_specs()
                if s.render_config is not None
                for f in dataclasses.fields(s.render_config)
            }
            render = {k: v for k, v in data["render"].items() if k in own or k not in theirs}
            data = {**data, "render": render}
        return run_config_type(spec), data

    def __reduce__(self):  # pickling (torchrun's broadcast): the subclass is made at run time
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return _rebuild, (self.model, values)

    @property
    def model_config(self):
        """The chosen model's section (None for a model without settings)."""
        return model_spec(self.model).settings(self)


def _rebuild(model: str, values: dict) -> RunConfig:
    return run_config_type(model_spec(model))(**values)


def _rebuild_render(model: str, values: dict):
    return render_config_type(model_spec(model))(**values)


@functools.cache
def render_config_type(spec: ModelSpec) -> type:
    """The ``render:`` section of runs of ``spec``'s model: `RenderConfig` and its own keys."""
    if spec.render_config is None:
        return RenderConfig
    own = spec.render_config

    def validate(self) -> None:
        RenderConfig.validate(self)
        own.validate(self)

    def reduce(self):  # pickling (torchrun's broadcast): the class is made at run time
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return _rebuild_render, (spec.name, values)

    namespace = {"__module__": __name__, "validate": validate, "__reduce__": reduce}
    return dataclasses.make_dataclass(
        f"RenderConfig_{spec.name}", [], bases=(own, RenderConfig), namespace=namespace
    )


@functools.cache
def _run_config_type(spec: ModelSpec) -> type:
    if spec.key is None:
        fields = []
    else:
        doc = f"{spec.label} settings (model: {spec.name})"
        fields = [
            (spec.key, spec.config, _field(default_factory=spec.config, metadata={"doc": doc}))
        ]
    render = render_config_type(spec)
    if render is not RenderConfig:
        meta = {"doc": "integral-mode rendering"}
        fields.append(("render", render, _field(default_factory=render, metadata=meta)))
    return dataclasses.make_dataclass(
        f"RunConfig_{spec.name}", fields, bases=(RunConfig,), namespace={"__module__": __name__}
    )


def run_config_type(spec: ModelSpec) -> type:
    """The `RunConfig` subclass of runs of ``spec``'s model: its section as the last field."""
    return _run_config_type(spec)


def describe_run_config() -> str:
    """The ``autoint train --help`` text: every field of a run of the default model, then the
    section of each other registered model, then each registered sampler's settings."""
    default = model_spec(DEFAULT_MODEL)
    text = describe_fields(run_config_type(default))
    for spec in model_specs():
        if spec.key and spec is not default:
            section = [
                (spec.key, spec.config, run_config_type(spec).__dataclass_fields__[spec.key])
            ]
            text += "\n" + describe_fields(dataclasses.make_dataclass("Section", section))
    for sampler in sampler_specs():  # any model's <section>.sampler takes any of them
        doc = f"{sampler.doc} (<model section>.sampler.kind: {sampler.kind})"
        meta = _field(default_factory=sampler.config, metadata={"doc": doc})
        section = dataclasses.make_dataclass("Section", [("sampler", sampler.config, meta)])
        text += "\n" + describe_fields(section)
    return text
