"""A run folder: ``config.yaml`` (the resolved config), ``checkpoints/``, renders and metrics.
Shared by `autoint train`, `render` and `eval`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..config import dump_config, load_config
from ..data import detect_format, load_scene
from ..data.builtin import builtin_format, builtin_path
from ..data.carve import estimate_box
from ..device import pick_device
from ..errors import UserError
from ..fileio import write_text
from ..stamps import stamp_lines, stamps
from .checkpoint import latest_checkpoint, load_checkpoint
from .config import RunConfig
from .sources import SceneRaySource

CONFIG_NAME = "config.yaml"


def resolve_run(
    config: str | None, overrides: list[str], run_dir: str | None
) -> tuple[RunConfig, Path, bool]:
    """The config and folder of a run to train. An existing run folder with checkpoints is
    resumed with its saved config (plus ``overrides``); returns (cfg, folder, resuming)."""
    if (
        run_dir is not None
        and (Path(run_dir) / CONFIG_NAME).is_file()
        and latest_checkpoint(run_dir) is not None
    ):
        cfg = load_config(RunConfig, Path(run_dir) / CONFIG_NAME, overrides)
        return cfg, Path(run_dir), True
    cfg = load_config(RunConfig, config, overrides)
    folder = Path(run_dir) if run_dir else Path("runs") / cfg.name
    if latest_checkpoint(folder) is not None:
        saved = load_config(RunConfig, folder / CONFIG_NAME, overrides)
        return saved, folder, True
    folder.mkdir(parents=True, exist_ok=True)
    header = stamp_lines(stamps(pick_device(cfg.device), cfg.train.seed))
    write_text(folder / CONFIG_NAME, dump_config(cfg, header=header))
    return cfg, folder, False


def load_run(run_dir: str, overrides: list[str] = ()) -> tuple[RunConfig, dict]:
    """The saved config and latest checkpoint of a trained run."""
    folder = Path(run_dir)
    if not (folder / CONFIG_NAME).is_file():
        raise UserError(
            f"{folder}: not a run folder (no {CONFIG_NAME}; train one with `autoint train`)"
        )
    cfg = load_config(RunConfig, folder / CONFIG_NAME, list(overrides))
    ckpt = latest_checkpoint(folder)
    if ckpt is None:
        raise UserError(f"{folder}: no checkpoint yet (train it first)")
    return cfg, load_checkpoint(ckpt)


def scene_box(cfg: RunConfig, scene) -> np.ndarray | None:
    """The box [2, 3] that ``data.aabb`` names for ``scene`` (None: no clipping)."""
    aabb = cfg.data.aabb
    if aabb is None:
        return None
    if aabb == "scene":
        if scene.bounding_box is None:
            raise UserError(
                f"data.aabb: scene: {scene.source} records no bounding box "
                "(give the box as [[x, y, z], [x, y, z]] or use estimate)"
            )
        return np.asarray(scene.bounding_box, np.float32)
    if aabb == "estimate":
        if "alpha" not in scene.extra:
            raise UserError(
                f"data.aabb: estimate: {scene.source} is not a Blender scene (no alpha masks)"
            )
        return estimate_box(scene, scene.extra.pop("alpha"))
    return np.asarray(aabb, np.float32)


def scene_source(cfg: RunConfig) -> SceneRaySource:
    """Load the run's scene and wrap it as a ray source (rays clipped to ``data.aabb``)."""
    d = cfg.data
    path, fmt = d.path, d.format
    if (builtin := builtin_format(path, fmt)) is not None:
        fmt, path = builtin, builtin_path(builtin, size=d.builtin_size, views=d.builtin_views)
    folder = Path(path)
    if fmt == "auto" and folder.is_dir():
        fmt = detect_format(folder)
    alpha = {"keep_alpha": True} if d.aabb == "estimate" and fmt == "blender" else {}
    scene = load_scene(path, fmt, d.factor, d.background, **alpha)
    return SceneRaySource(scene, scene_box(cfg, scene))
