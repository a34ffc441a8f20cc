"""The run configuration: what `autoint train` reads from YAML and saves in the run folder."""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field as _field

from ..config import ConfigValueError
from ..render.field import STOP_GROUP, FieldConfig
from ..render.nerf import NerfConfig
from ..render.registry import model_names

ZERO_MEANS = {"threads": "torch's default", "val_every": "never", "lr_decay_steps": "the whole run"}
AABB_MODES = ("scene", "estimate")


@dataclass
class DataConfig:
    path: str = "builtin"  # scene folder, or 'builtin' for the procedural scene
    format: str = "auto"  # auto, blender, llff or deepvoxels
    factor: int = 1  # image downscale factor (Blender 800 → 100 is 8; LLFF 8 is 504×378)
    background: str = "white"  # Blender compositing: white, black or none
    val_views: int = 1  # validation views rendered at each validation step
    builtin_size: int = 48  # built-in scene: image size in pixels
    builtin_views: int = 24  # built-in scene: number of training views
    # Clip rays to a box (Blender-style scenes): [[xmin, ymin, zmin], [xmax, ymax, zmax]],
    # 'scene' (the box the dataset records), 'estimate' (carved from the training alpha), or
    # null (no clipping). Rays that miss the box get the background with no network call.
    aabb: str | list[list[float]] | None = None  # the scene's box: list, scene, estimate or null

    def validate(self) -> None:
        if self.factor < 1:
            raise ConfigValueError("factor", "must be ≥ 1")
        if self.background not in ("white", "black", "none"):
            raise ConfigValueError("background", "must be white, black or none")
        for key in ("val_views", "builtin_views"):
            if getattr(self, key) < 1:
                raise ConfigValueError(key, "must be ≥ 1")
        if self.builtin_size < 8:
            raise ConfigValueError("builtin_size", "must be ≥ 8 pixels")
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
    precision: str = "fp32"  # fp32, bf16 or fp16 (autocast for the grad networks; fp16 adds
    # loss scaling, for GPUs without bf16)
    fused_kernels: bool = False  # torch.compile-fused jet kernels (seconds to compile once)
    threads: int = 0  # CPU threads for torch (0: torch's default; 1 is fastest on a busy CPU)
    log_every: int = 25  # steps between progress updates and log.csv rows
    val_every: int = 500  # steps between validation renders (integral mode); 0: never
    ckpt_every: int = 500  # steps between checkpoints (and one at the end)
    keep_checkpoints: int = 3  # newest checkpoints kept
    max_minutes: float = 0.0  # stop (and checkpoint) after this much training time; 0: off
    clock: str = "wall"  # what max_minutes counts: wall (elapsed) or cpu (this process's CPU time)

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
        if not 0 < self.lr_decay_gamma <= 1:
            raise ConfigValueError("lr_decay_gamma", "must be in (0, 1]")
        if self.precision not in ("fp32", "bf16", "fp16"):
            raise ConfigValueError("precision", "must be fp32, bf16 or fp16")
        if self.max_minutes < 0:
            raise ConfigValueError("max_minutes", "must be ≥ 0")
        if self.clock not in ("wall", "cpu"):
            raise ConfigValueError("clock", "must be wall or cpu")


@dataclass
class RenderConfig:
    chunk: int = 8192  # rays per integral-mode rendering pass
    fps: int = 30  # frame rate of rendered videos
    precision: str = "fp32"  # fp32 or fp64 evaluation of Φ at the posts
    early_stop: float = 1e-4  # AutoInt: stop a ray once its transmittance is ≤ this (0: off)
    stop_group: int = STOP_GROUP  # AutoInt: sections evaluated between early-stop checks

    def validate(self) -> None:
        for key in ("chunk", "fps"):
            if getattr(self, key) < 1:
                raise ConfigValueError(key, "must be ≥ 1")
        if self.precision not in ("fp32", "fp64"):
            raise ConfigValueError("precision", "must be fp32 or fp64")
        if not 0.0 <= self.early_stop < 1.0:
            raise ConfigValueError("early_stop", "must be in [0, 1)")
        if self.stop_group < 1:
            raise ConfigValueError("stop_group", "must be ≥ 1")


@dataclass
class RunConfig:
    name: str = "run"  # run folder name under runs/
    model: str = "autoint"  # the model: autoint (section `field`) or nerf (section `nerf`)
    device: str = "auto"  # auto, cpu, cuda, cuda:k or mps
    data: DataConfig = _field(default_factory=DataConfig)  # the scene
    field: FieldConfig = _field(default_factory=FieldConfig)  # the AutoInt radiance field
    nerf: NerfConfig = _field(default_factory=NerfConfig)  # the NeRF baseline (model: nerf)
    train: TrainConfig = _field(default_factory=TrainConfig)  # optimisation
    render: RenderConfig = _field(default_factory=RenderConfig)  # integral-mode rendering

    def validate(self) -> None:
        if self.model not in model_names():
            raise ConfigValueError("model", f"must be one of {', '.join(model_names())}")
