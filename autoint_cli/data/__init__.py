"""Scene datasets: one :func:`load_scene` for Blender, LLFF and DeepVoxels folders and the
built-in procedural scene. Datasets know nothing of networks (nothing here imports the engine).
"""

from __future__ import annotations

from pathlib import Path

from ..catalog import FORMATS
from ..errors import UserError
from .blender import load_blender
from .deepvoxels import load_deepvoxels
from .llff import load_llff
from .scene import Intrinsics, SceneData, require_folder
from .transforms import load_transforms

__all__ = ["FORMATS", "Intrinsics", "SceneData", "detect_format", "load_scene", "scene_problem"]

#: downscale factor used when none is given: LLFF trains at 1/8 (504×378) as in AutoInt/NeRF.
DEFAULT_FACTOR = {"blender": 1, "llff": 8, "deepvoxels": 1, "transforms": 1}
LOADERS = {
    "blender": load_blender,
    "llff": load_llff,
    "deepvoxels": load_deepvoxels,
    "transforms": load_transforms,
}
#: the scene options `load_scene` takes for every format, and the formats that use each
SCENE_OPTIONS = {
    "near": ("blender", "llff", "transforms", "deepvoxels"),
    "far": ("blender", "llff", "transforms", "deepvoxels"),
    "ndc": ("llff",),
    "spherify": ("llff",),
    "holdout_every": ("llff", "transforms"),  # the others have their own split files
}


def detect_format(path: Path) -> str:
    """'blender', 'llff', 'transforms' or 'deepvoxels' from the files in ``path``;
    ``UserError`` if none."""
    if (path / "poses_bounds.npy").is_file():
        return "llff"
    if any(path.glob("transforms_*.json")):
        return "blender"
    if (path / "transforms.json").is_file():
        return "transforms"
    if (path / "intrinsics.txt").is_file() or any(path.glob("train/**/intrinsics.txt")):
        return "deepvoxels"
    raise UserError(
        f"{path}: not a recognised scene (no transforms_<split>.json, transforms.json, "
        "poses_bounds.npy or intrinsics.txt)"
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
        format: ``"auto"`` (from the files present), ``"blender"``, ``"llff"``,
            ``"transforms"`` (one ``transforms.json``), ``"deepvoxels"``.
        factor: integer downscale; default 1 (LLFF: 8, i.e. 504×378 for real scenes; the
            built-in scene: 1).
        background: ``"white"``, ``"black"`` or ``"none"`` (keep RGBA); default white for
            Blender/DeepVoxels, and for LLFF what the scene records (real LLFF photos: black).
        options: ``near, far, ndc, spherify, holdout_every`` (None: the format's default;
            ``ndc``/``spherify`` are LLFF's, ``holdout_every`` is LLFF's ``llffhold``), and
            the rest passed to the format's loader — Blender: ``splits, eval_every``; LLFF:
            ``recenter, bd_factor``; DeepVoxels: ``scene, seed, train_fraction``.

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
    if format not in LOADERS:  # the FORMATS of the paper datasets, and transforms.json
        raise UserError(f"{root}: unknown format {format!r} (auto, {', '.join(LOADERS)})")
    factor = DEFAULT_FACTOR[format] if factor is None else factor
    loader = LOADERS[format]
    options = _scene_options(root, format, options)
    if background is not None:
        options["background"] = background
    return loader(root, factor=factor, **options)


def _scene_options(root: Path, format: str, options: dict) -> dict:
    """The format-neutral options (``near, far, ndc, spherify, holdout_every``; None: the
    format's default) as the format's loader names them; one set for a format without it is
    refused."""
    out = dict(options)
    for key, formats in SCENE_OPTIONS.items():
        value = out.pop(key, None)
        if value is None:
            continue
        if format not in formats:
            if key == "holdout_every":
                continue
            raise UserError(
                f"{root}: {key} cannot be set for a {format} scene ({', '.join(formats)})"
            )
        out["llffhold" if key == "holdout_every" and format == "llff" else key] = value
    return out


def scene_problem(folder: Path, dataset: str) -> str | None:
    """What keeps ``folder`` from being a ``dataset`` scene, as the loaders see it (None: ok)."""
    if not folder.is_dir():
        return f"{folder}: no such folder"
    try:
        found = detect_format(folder)
    except UserError as e:
        return str(e)
    return None if found == dataset else f"{folder}: a {found} scene, not {dataset}"
