"""A run folder: ``config.yaml`` (the resolved config), ``checkpoints/``, renders and metrics.
Shared by `autoint train`, `render` and `eval`."""

from __future__ import annotations

from pathlib import Path

from ..config import load_config, save_config
from ..data import load_scene
from ..data.builtin import FORMATS, builtin_path
from ..errors import UserError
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
    save_config(cfg, folder / CONFIG_NAME)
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


def scene_source(cfg: RunConfig) -> SceneRaySource:
    """Load the run's scene and wrap it as a ray source."""
    d = cfg.data
    path, fmt = d.path, d.format
    if path == "builtin" or path.startswith("builtin:"):
        fmt = path.partition(":")[2] or (fmt if fmt != "auto" else "blender")
        if fmt not in FORMATS:
            raise UserError(f"data.path {path!r}: unknown built-in format (blender, llff)")
        path = builtin_path(fmt, size=d.builtin_size, views=d.builtin_views)
    return SceneRaySource(load_scene(path, fmt, d.factor, d.background))
