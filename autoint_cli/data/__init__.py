"""Scene datasets: one :func:`load_scene` for Blender, LLFF and DeepVoxels folders and the
built-in procedural scene. Datasets know nothing of networks (nothing here imports the engine).
"""

from __future__ import annotations

from pathlib import Path

from ..catalog import FORMATS
from ..errors import UserError
from ..plugins import FORMAT_PLUGINS, load_plugins
from .blender import load_blender
from .builtin import builtin_format, builtin_path
from .deepvoxels import load_deepvoxels
from .formats import (
    NEUTRAL_OPTIONS,
    SceneFormat,
    format_names,
    formats,
    register_format,
    scene_format,
)
from .llff import load_llff
from .scene import Intrinsics, SceneData, require_folder
from .transforms import load_transforms

__all__ = [
    "FORMATS",
    "Intrinsics",
    "SceneData",
    "SceneFormat",
    "detect_format",
    "format_names",
    "load_scene",
    "register_format",
    "scene_problem",
]

# Detection order: LLFF's poses_bounds.npy first (an LLFF folder may hold a transforms.json
# too), then Blender's split files, nerfstudio's single transforms.json, DeepVoxels.
register_format(
    SceneFormat(
        "llff",
        load_llff,
        lambda p: (p / "poses_bounds.npy").is_file(),
        "poses_bounds.npy",
        default_factor=8,  # LLFF trains at 1/8 (504×378) as in AutoInt/NeRF
        options={
            "near": "near",
            "far": "far",
            "ndc": "ndc",
            "spherify": "spherify",
            "holdout_every": "llffhold",
        },
    )
)
register_format(
    SceneFormat(
        "blender",
        load_blender,
        lambda p: any(p.glob("transforms_*.json")),
        "transforms_<split>.json",
    )
)
register_format(
    SceneFormat(
        "transforms",
        load_transforms,
        lambda p: (p / "transforms.json").is_file(),
        "transforms.json",
        options={"near": "near", "far": "far", "holdout_every": "holdout_every"},
    )
)
register_format(
    SceneFormat(
        "deepvoxels",
        load_deepvoxels,
        lambda p: (p / "intrinsics.txt").is_file() or any(p.glob("train/**/intrinsics.txt")),
        "intrinsics.txt",
    )
)


def load_installed_formats() -> list[str]:
    """Register the formats installed packages offer (entry points ``autoint.formats``),
    detected after the built-in ones."""
    return load_plugins(FORMAT_PLUGINS, SceneFormat, register_format)


load_installed_formats()


def detect_format(path: Path) -> str:
    """The registered format whose marker ``path`` holds (tried in registration order:
    ``llff``, ``blender``, ``transforms``, ``deepvoxels``, then any added); ``UserError`` if
    none."""
    for fmt in formats():
        if fmt.detect(path):
            return fmt.name
    markers = ", ".join(f.marker for f in formats())
    raise UserError(f"{path}: not a recognised scene (no {markers})")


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

    fmt = builtin_format(path, format)
    if fmt is not None:
        path, format = builtin_path(fmt), fmt
        factor = 1 if factor is None else factor  # the built-in scene is already small
    root = Path(path)
    require_folder(root)
    if format == "auto":
        format = detect_format(root)
    fmt = scene_format(format)
    if fmt is None:
        raise UserError(f"{root}: unknown format {format!r} (auto, {', '.join(format_names())})")
    factor = fmt.default_factor if factor is None else factor
    options = _scene_options(root, fmt, options)
    if background is not None:
        options["background"] = background
    return fmt.load(root, factor=factor, **options)


def _scene_options(root: Path, fmt: SceneFormat, options: dict) -> dict:
    """The format-neutral options (``near, far, ndc, spherify, holdout_every``; None: the
    format's default) as the format's loader names them; one set for a format without it is
    refused (``holdout_every`` is ignored there: such formats have their own split files)."""
    out = dict(options)
    for key in NEUTRAL_OPTIONS:
        value = out.pop(key, None)
        if value is None:
            continue
        if key not in fmt.options:
            if key == "holdout_every":
                continue
            takes = [f.name for f in formats() if key in f.options]
            raise UserError(
                f"{root}: {key} cannot be set for a {fmt.name} scene ({', '.join(takes)})"
            )
        out[fmt.options[key]] = value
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
