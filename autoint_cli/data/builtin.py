"""The built-in scene on disk: cameras, and writers for the Blender, LLFF and DeepVoxels formats.

Each writer renders :class:`~autoint_cli.data.procedural.ProceduralScene` with the reference
volume renderer and stores it exactly as the real datasets are stored, so the loaders read it
with no special case:

- Blender: cameras on a sphere of radius 4 around the origin (world z up, elevations −20°…70°,
  seeded; the test split is an even orbit at 30°), ``camera_angle_x`` of NeRF-synthetic, RGBA
  PNGs with straight alpha (so the loader's white compositing reproduces the white render).
- LLFF: forward-facing cameras on a jittered grid in the plane z = 4.5 looking at the origin
  (world y up), 4:3 images (W = size, H = 3·size/4) in ``images/`` plus ``images_<f>/``
  box-downscaled from them, ``poses_bounds.npy`` in LLFF's [down, right, back] convention with
  per-view depth bounds of the bounding box, and ``autoint_scene.json`` (white background).
- DeepVoxels: sphere cameras, OpenCV-axis camera-to-world ``pose/*.txt``, ``rgb/*.png`` on
  white and ``intrinsics.txt``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from ..catalog import FORMATS
from ..errors import UserError
from ..fileio import to_uint8, write_png
from ..paths import cache_root
from . import images as imgs
from .procedural import CAMERA_ANGLE_X, ProceduralScene
from .scene import Intrinsics


@dataclass
class Written:
    """What a writer stored: OpenGL camera-to-world poses [n, 4, 4] (float64), the float renders
    composited on white [n, H, W, 3], alpha [n, H, W], the uint8 arrays written, and files."""

    poses: np.ndarray
    rgb: np.ndarray
    alpha: np.ndarray
    stored: np.ndarray
    files: list[Path]
    intrinsics: Intrinsics


def look_at(eye, target, up) -> np.ndarray:
    """[4, 4] OpenGL camera-to-world at ``eye`` looking at ``target`` with ``up`` roughly up."""
    eye, target, up = (np.asarray(v, np.float64) for v in (eye, target, up))
    back = eye - target
    back /= np.linalg.norm(back)
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, np.cross(back, right), back, eye
    return m


def sphere_cameras(n: int, rng: np.random.Generator, radius: float = 4.0) -> np.ndarray:
    """``n`` cameras looking at the origin from random points of a sphere (z up), elevation
    uniform in sin between −20° and 70° (no poles, where 'up' is degenerate)."""
    z = rng.uniform(math.sin(math.radians(-20)), math.sin(math.radians(70)), n)
    phi = rng.uniform(0, 2 * math.pi, n)
    rxy = np.sqrt(1 - z**2)
    pts = radius * np.stack([rxy * np.cos(phi), rxy * np.sin(phi), z], -1)
    return np.stack([look_at(p, (0, 0, 0), (0, 0, 1)) for p in pts])


def orbit_cameras(n: int, radius: float = 4.0, elevation: float = 30.0) -> np.ndarray:
    """``n`` cameras evenly spaced in azimuth at one elevation (degrees), looking at the origin."""
    el = math.radians(elevation)
    out = []
    for phi in np.linspace(0, 2 * math.pi, n, endpoint=False):
        p = radius * np.array([math.cos(el) * math.cos(phi), math.cos(el) * math.sin(phi), 0])
        p[2] = radius * math.sin(el)
        out.append(look_at(p, (0, 0, 0), (0, 0, 1)))
    return np.stack(out)


def forward_cameras(n: int, rng: np.random.Generator, distance: float = 4.5, spread: float = 0.6):
    """``n`` forward-facing cameras (world y up, looking along −z at the origin) on a jittered
    grid in the plane z = ``distance``, like a hand-held LLFF capture."""
    side = math.ceil(math.sqrt(n))
    grid = (np.arange(side) + 0.5) / side * 2 - 1
    gx, gy = np.meshgrid(grid, grid)
    pts = np.stack([gx.ravel(), gy.ravel()], -1)[:n] * spread
    pts += rng.uniform(-0.25, 0.25, pts.shape) * spread / side
    return np.stack([look_at((x, y, distance), (0, 0, 0), (0, 1, 0)) for x, y in pts])


def focal_for(width: int, camera_angle_x: float = CAMERA_ANGLE_X) -> float:
    return 0.5 * width / math.tan(0.5 * camera_angle_x)


def _render(scene, poses, k: Intrinsics, near, far, n_samples):
    rgb, alpha = zip(*(scene.render_view(k, c, near, far, n_samples) for c in poses), strict=True)
    premult, alpha = np.stack(rgb), np.stack(alpha)
    return premult + (1.0 - alpha[..., None]), alpha  # composited on white


def _clear_images(folder: Path) -> None:
    # A rerun with fewer views must not leave stale frames behind (the LLFF loader counts files).
    if folder.is_dir():
        for f in imgs.list_images(folder):
            f.unlink()


def write_blender(
    out: str | Path,
    size: int = 64,
    views: int = 20,
    test_views: int = 5,
    seed: int = 0,
    n_samples: int = 256,
    scene: ProceduralScene | None = None,
) -> dict[str, Written]:
    """Write the scene as a NeRF-synthetic folder: ``views`` train, ``test_views`` val and
    ``test_views`` test cameras; returns what was written per split."""
    scene = scene or ProceduralScene()
    out = Path(out)
    rng = np.random.default_rng(seed)
    f = focal_for(size)
    k = Intrinsics(f, f, size / 2, size / 2, size, size)
    cams = {
        "train": sphere_cameras(views, rng),
        "val": sphere_cameras(test_views, rng),
        "test": orbit_cameras(test_views),
    }
    result = {}
    for split, poses in cams.items():
        rgb, alpha = _render(scene, poses, k, 2.0, 6.0, n_samples)
        # straight alpha: the colour where the volume is seen, ∼ premult / alpha
        straight = np.where(
            alpha[..., None] > 0,
            (rgb - (1 - alpha[..., None])) / np.maximum(alpha, 1e-8)[..., None],
            0,
        )
        rgba = to_uint8(np.concatenate([np.clip(straight, 0, 1), alpha[..., None]], -1))
        _clear_images(out / split)
        frames, files = [], []
        for i, (c2w, im) in enumerate(zip(poses, rgba, strict=True)):
            path = out / split / f"r_{i}.png"
            write_png(path, im)
            files.append(path)
            frames.append(
                {"file_path": f"./{split}/r_{i}", "rotation": 0.0, "transform_matrix": c2w.tolist()}
            )
        meta = {
            "camera_angle_x": CAMERA_ANGLE_X,
            "bounding_box": scene.bounding_box.tolist(),
            "generator": f"autoint {__version__} make-scene (seed {seed}, {n_samples} samples)",
            "frames": frames,
        }
        (out / f"transforms_{split}.json").write_text(json.dumps(meta, indent=2))
        result[split] = Written(poses, rgb, alpha, rgba, files, k)
    return result


def llff_rows(poses: np.ndarray, k: Intrinsics, bounds: np.ndarray) -> np.ndarray:
    """OpenGL camera-to-world [n, 4, 4] → ``poses_bounds.npy`` rows [n, 17]: the 3×5 matrix with
    columns [down, right, back, centre, (H, W, focal)] flattened row-major, then near, far."""
    r = poses[:, :3, :3]
    cols = np.stack([-r[:, :, 1], r[:, :, 0], r[:, :, 2], poses[:, :3, 3]], -1)
    hwf = np.broadcast_to(np.array([k.height, k.width, k.focal_x], float)[:, None], (len(r), 3, 1))
    m = np.concatenate([cols, hwf], -1)
    return np.concatenate([m.reshape(len(r), 15), bounds], -1)


def box_depths(poses: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Per-view (min, max) camera depth of the 8 corners of ``box`` [2, 3] → [n, 2]."""
    corners = np.array(
        [[box[i, 0], box[j, 1], box[l, 2]] for i in (0, 1) for j in (0, 1) for l in (0, 1)]
    )
    w2c = np.linalg.inv(poses)
    cam = np.einsum("nij,kj->nki", w2c[:, :3, :3], corners) + w2c[:, None, :3, 3]
    depth = -cam[..., 2]
    return np.stack([np.maximum(depth.min(1), 0.05), depth.max(1)], -1)


def write_llff(
    out: str | Path,
    size: int = 64,
    views: int = 20,
    seed: int = 0,
    factors: tuple[int, ...] = (2,),
    n_samples: int = 256,
    scene: ProceduralScene | None = None,
) -> Written:
    """Write the scene as an LLFF folder (full-resolution ``images/`` and ``images_<f>/`` for
    each factor in ``factors`` that divides W × H). Returns the full-resolution render."""
    scene = scene or ProceduralScene()
    out = Path(out)
    rng = np.random.default_rng(seed)
    w, h = size, (3 * size) // 4
    f = focal_for(w)
    k = Intrinsics(f, f, w / 2, h / 2, h, w)
    poses = forward_cameras(views, rng)
    rgb, alpha = _render(scene, poses, k, 0.0, math.inf, n_samples)
    stored = to_uint8(rgb)
    _clear_images(out / "images")
    files = []
    for i, im in enumerate(stored):
        files.append(out / "images" / f"image{i:03d}.png")
        write_png(files[-1], im)
    for fac in factors:
        if fac == 1 or h % fac or w % fac:
            continue
        _clear_images(out / f"images_{fac}")
        for i, im in enumerate(stored):
            small = imgs.downscale(im.astype(np.float32) / 255.0, fac)
            write_png(out / f"images_{fac}" / f"image{i:03d}.png", small)
    rows = llff_rows(poses, k, box_depths(poses, scene.bounding_box))
    np.save(out / "poses_bounds.npy", rows)
    info = {
        "background": "white",
        "bounding_box": scene.bounding_box.tolist(),
        "generator": f"autoint {__version__} make-scene (seed {seed}, {n_samples} samples)",
    }
    (out / "autoint_scene.json").write_text(json.dumps(info, indent=2))
    return Written(poses, rgb, alpha, stored, files, k)


def write_deepvoxels(
    out: str | Path,
    size: int = 64,
    views: int = 20,
    seed: int = 0,
    n_samples: int = 256,
    scene: ProceduralScene | None = None,
) -> Written:
    """Write the scene as a single DeepVoxels folder (``intrinsics.txt``, ``pose/``, ``rgb/``)."""
    scene = scene or ProceduralScene()
    out = Path(out)
    rng = np.random.default_rng(seed)
    f = focal_for(size)
    k = Intrinsics(f, f, size / 2, size / 2, size, size)
    poses = sphere_cameras(views, rng)
    rgb, alpha = _render(scene, poses, k, 2.0, 6.0, n_samples)
    stored = to_uint8(rgb)
    _clear_images(out / "rgb")
    (out / "pose").mkdir(parents=True, exist_ok=True)
    for old in (out / "pose").glob("*.txt"):
        old.unlink()
    files = []
    flip = np.diag([1.0, -1.0, -1.0, 1.0])  # OpenGL → OpenCV camera axes (its own inverse)
    for i, (c2w, im) in enumerate(zip(poses, stored, strict=True)):
        files.append(out / "rgb" / f"{i:06d}.png")
        write_png(files[-1], im)
        cv = c2w @ flip
        (out / "pose" / f"{i:06d}.txt").write_text(" ".join(f"{v:.17g}" for v in cv.ravel()) + "\n")
    (out / "intrinsics.txt").write_text(
        f"{f:.17g} {size / 2:g} {size / 2:g} 0.\n0. 0. 0.\n0.\n1.\n{size} {size}\n0\n"
    )
    return Written(poses, rgb, alpha, stored, files, k)


def make_scene(
    out: str | Path,
    formats: tuple[str, ...] = ("blender", "llff"),
    size: int = 64,
    views: int = 20,
    test_views: int = 5,
    seed: int = 0,
    n_samples: int = 256,
) -> dict[str, Path]:
    """Write the built-in scene in each of ``formats``: into ``out`` itself for one format, into
    ``out/<format>/`` for several. Returns format → folder."""
    out = Path(out)
    folders = {fmt: out if len(formats) == 1 else out / fmt for fmt in formats}
    for fmt, folder in folders.items():
        folder.mkdir(parents=True, exist_ok=True)
        if fmt == "blender":
            write_blender(folder, size, views, test_views, seed, n_samples)
        elif fmt == "llff":
            write_llff(folder, size, views, seed, n_samples=n_samples)
        elif fmt == "deepvoxels":
            write_deepvoxels(folder, size, views, seed, n_samples)
        else:
            raise ValueError(f"unknown format {fmt!r}")
    return folders


def cache_dir() -> Path:
    """Where generated built-in scenes are kept: the cache root (`autoint_cli.paths`)."""
    return cache_root()


def builtin_format(path: str | os.PathLike, format: str = "auto") -> str | None:
    """The format of the built-in scene that ``path`` names — ``"builtin"`` (``format``, or
    Blender for ``"auto"``) or ``"builtin:<format>"`` — or None when ``path`` is a folder.

    >>> builtin_format("builtin:llff"), builtin_format("builtin"), builtin_format("scenes/lego")
    ('llff', 'blender', None)
    """
    text = str(path)
    if text != "builtin" and not text.startswith("builtin:"):
        return None
    fmt = text.partition(":")[2] or (format if format != "auto" else "blender")
    if fmt not in FORMATS:
        raise UserError(f"{text}: unknown built-in format {fmt!r} ({', '.join(FORMATS)})")
    return fmt


def builtin_path(
    fmt: str = "blender", size: int = 64, views: int = 20, seed: int = 0, root: Path | None = None
) -> Path:
    """Folder of the built-in scene in format ``fmt``, generated (seconds) on first use and
    cached under :func:`cache_dir` keyed by version and parameters."""
    root = Path(root) if root else cache_dir()
    folder = root / f"builtin-{__version__}-{fmt}-s{size}-v{views}-seed{seed}"
    if not folder.is_dir():
        root.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=root))
        try:
            make_scene(tmp, (fmt,), size=size, views=views, seed=seed)
            try:
                tmp.rename(folder)  # atomic: a concurrent generator's copy wins, ours is dropped
            except OSError:
                shutil.rmtree(tmp, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return folder
