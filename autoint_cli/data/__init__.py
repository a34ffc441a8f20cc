"""Scene datasets: one :func:`load_scene` for Blender, LLFF and DeepVoxels folders and the
built-in procedural scene. Datasets know nothing of networks (nothing here imports the engine).
"""

from __future__ import annotations

from pathlib import Path

from ..errors import UserError
from .blender import load_blender
from .catalog import FORMATS
from .deepvoxels import load_deepvoxels
from .llff import load_llff
from .scene import Intrinsics, SceneData, require_folder

__all__ = ["Intrinsics", "SceneData", "detect_format", "load_scene"]

#: downscale factor used when none is given: LLFF trains at 1/8 (504×378) as in AutoInt/NeRF.
DEFAULT_FACTOR = {"blender": 1, "llff": 8, "deepvoxels": 1}


def detect_format(path: Path) -> str:
    """'blender', 'llff' or 'deepvoxels' from the files in ``path``; ``UserError`` if none."""
    if (path / "poses_bounds.npy").is_file():
        return "llff"
    if any(path.glob("transforms_*.json")):
        return "blender"
    if (path / "intrinsics.txt").is_file() or any(path.glob("train/**/intrinsics.txt")):
        return "deepvoxels"
    raise UserError(
        f"{path}: not a recognised scene (no transforms_<split>.json, poses_bounds.npy "
        "or intrinsics.txt)"
    )


def load_scene(
    path: str | Path,
    format: str = "auto",
    factor: int | None = None,
    background: str | None = None,
    **options,
) -> SceneData:
    """Load a scene folder.

    Args:
        path: the scene folder, or ``"builtin"`` / ``"builtin:<format>"`` for the built-in
            procedural scene (generated in seconds on first use and cached).
        format: ``"auto"`` (from the files present), ``"blender"``, ``"llff"``, ``"deepvoxels"``.
        factor: integer downscale; default 1 (LLFF: 8, i.e. 504×378 for real scenes; the
            built-in scene: 1).
        background: ``"white"``, ``"black"`` or ``"none"`` (keep RGBA); default white for
            Blender/DeepVoxels, and for LLFF what the scene records (real LLFF photos: black).
        options: passed to the format's loader — Blender: ``near, far, splits, eval_every``;
            LLFF: ``ndc, recenter, bd_factor, spherify, llffhold``; DeepVoxels: ``scene, seed,
            train_fraction, near, far``.

    Example::

        scene = load_scene("nerf_synthetic/lego", factor=2)
        scene.images.shape, scene.splits["test"].size  # (400, 400, 400, 3), 200
    """
    from .builtin import builtin_format, builtin_path

    fmt = builtin_format(path, format)
    if fmt is not None:
        path, format = builtin_path(fmt), fmt
        factor = 1 if factor is None else factor  # the built-in scene is already small
    root = Path(path)
    require_folder(root)
    if format == "auto":
        format = detect_format(root)
    if format not in FORMATS:
        raise UserError(f"{root}: unknown format {format!r} (auto, {', '.join(FORMATS)})")
    factor = DEFAULT_FACTOR[format] if factor is None else factor
    loader = {"blender": load_blender, "llff": load_llff, "deepvoxels": load_deepvoxels}[format]
    if background is not None:
        options["background"] = background
    return loader(root, factor=factor, **options)
