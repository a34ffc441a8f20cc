"""Single-file ``transforms.json`` scenes (the nerfstudio / instant-ngp layout).

One file lists every view: ``frames`` of ``file_path`` (relative to the folder, with or without
extension) and ``transform_matrix`` (camera-to-world, OpenGL axes), and the camera either once
at the top or per frame: ``fl_x fl_y cx cy w h`` (or ``camera_angle_x``). Read as well:

- ``camera_model`` and its distortion ``k1 k2 k3 k4 p1 p2``: the renderer is pinhole, so a
  nonzero coefficient is refused, naming the key (undistort the images first — ``autoint
  process-data`` does);
- ``near`` / ``far``: the ray bounds (``process-data`` writes them); without them Blender's
  2 and 6, unless the caller gives others;
- ``aabb_scale`` (instant-ngp's box side), kept in ``extra``;
- ``train_filenames`` / ``val_filenames`` / ``test_filenames`` (nerfstudio's split lists); else
  every ``holdout_every``-th view (0, k, 2k, …) is a test (and val) view, LLFF style;
- ``images_<factor>/`` beside the images folder, with the same file names, is used for a
  downscale when present (``process-data --downscale``); otherwise the images are area-filtered.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import UserError
from . import images as imgs
from .blender import _frame_image, _frame_pose, _intrinsics, read_json
from .scene import Intrinsics, SceneData, require_folder

FILE = "transforms.json"
PINHOLE_MODELS = ("PINHOLE", "SIMPLE_PINHOLE", "OPENCV", "SIMPLE_RADIAL", "RADIAL")
DISTORTION_KEYS = ("k1", "k2", "k3", "k4", "p1", "p2")


def _check_distortion(js: Path, meta: dict, i: int | None, frame: dict) -> None:
    where = "" if i is None else f"frame {i} "
    model = frame.get("camera_model", meta.get("camera_model", "PINHOLE"))
    if not isinstance(model, str) or model.upper() not in PINHOLE_MODELS:
        raise UserError(
            f"{js}: {where}'camera_model' {model!r} is not a perspective model autoint renders "
            f"({', '.join(PINHOLE_MODELS)} without distortion)"
        )
    for key in DISTORTION_KEYS:
        value = frame.get(key) if i is not None else meta.get(key)
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise UserError(f"{js}: {where}'{key}' must be a number, got {value!r}")
        if value != 0:
            raise UserError(
                f"{js}: {where}'{key}' is {value:g}: the images are distorted ({model}) and "
                "autoint renders a pinhole camera; undistort them first (autoint process-data "
                "does)"
            )


def _rigid(js: Path, i: int, m: np.ndarray) -> np.ndarray:
    """``m`` [4, 4] if it is a camera pose: bottom row 0 0 0 1 and a rotation (orthonormal,
    determinant +1, to 1e-4: files store a few decimals) on top; else ``UserError``. A scaled,
    sheared or mirrored matrix would train, but no camera moves like that."""
    where = f"{js}: frame {i} 'transform_matrix'"
    if np.abs(m[3] - [0, 0, 0, 1]).max() > 1e-6:
        row = ", ".join(f"{v:g}" for v in m[3])
        raise UserError(f"{where}: bottom row is [{row}], not [0, 0, 0, 1]")
    r = m[:3, :3]
    if np.abs(r.T @ r - np.eye(3)).max() > 1e-4 or np.linalg.det(r) < 0:
        raise UserError(
            f"{where}: its 3x3 part is not a rotation (orthonormal, determinant +1; got "
            f"determinant {np.linalg.det(r):.3g}): not a camera-to-world pose"
        )
    return m


def _number(js: Path, meta: dict, key: str) -> float | None:
    value = meta.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or value < 0:
        raise UserError(f"{js}: '{key}' must be a non-negative number, got {value!r}")
    return float(value)


def _splits(js: Path, meta: dict, names: list[str], holdout_every: int) -> dict[str, np.ndarray]:
    lists = {s: meta.get(f"{s}_filenames") for s in ("train", "val", "test")}
    if any(v is not None for v in lists.values()):
        index = {n: i for i, n in enumerate(names)}
        index |= {Path(n).with_suffix("").as_posix(): i for i, n in enumerate(names)}
        out = {}
        for split, files in lists.items():
            if files is None:
                continue
            if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
                raise UserError(f"{js}: '{split}_filenames' must be a list of file paths")
            bad = [f for f in files if f not in index and Path(f).as_posix() not in index]
            if bad:
                raise UserError(f"{js}: '{split}_filenames' names {bad[0]!r}, not a frame")
            out[split] = np.array([index.get(f, index.get(Path(f).as_posix())) for f in files])
        if "train" not in out:
            raise UserError(f"{js}: split lists given but no 'train_filenames'")
        out.setdefault("test", out.get("val", np.array([], np.int64)))
        out.setdefault("val", out["test"])
        return {k: v.astype(np.int64) for k, v in out.items()}
    n = len(names)
    test = np.arange(n)[::holdout_every] if holdout_every > 0 else np.array([], np.int64)
    train = np.setdiff1d(np.arange(n), test)
    return {"train": train.astype(np.int64), "val": test.astype(np.int64), "test": test.copy()}


def _downscaled(root: Path, files: list[Path], factor: int) -> list[Path] | None:
    """The same files in ``images_<factor>/`` beside their folder, if all are there."""
    if factor == 1:
        return None
    small = [p.parent.with_name(f"{p.parent.name}_{factor}") / p.name for p in files]
    return small if all(p.is_file() for p in small) else None


def load_transforms(
    path: str | Path,
    factor: int = 1,
    background: str = "white",
    near: float | None = None,
    far: float | None = None,
    holdout_every: int = 8,
    keep_alpha: bool = False,
) -> SceneData:
    """Load a folder holding one ``transforms.json`` (see the module docstring).
    ``keep_alpha``: also keep the downscaled alpha [n, H, W] of every view as
    ``extra["alpha"]`` (ones for RGB files), for ``data.aabb: estimate``.

    Example::

        scene = load_transforms("my_capture", factor=4)
        scene.splits["test"]  # array([ 0,  8, 16, ...])
    """
    root = Path(path)
    require_folder(root)
    js = root / FILE
    meta = read_json(js)
    if background not in imgs.BACKGROUNDS:
        raise UserError(f"{root}: unknown background {background!r} (white, black or none)")
    if holdout_every < 0:
        raise UserError(f"{root}: holdout_every must be >= 0, got {holdout_every}")
    frames = meta.get("frames")
    if not isinstance(frames, list) or not frames:
        raise UserError(f"{js}: no 'frames' list (or it is empty)")
    _check_distortion(js, meta, None, meta)
    for key in ("fl_x", "fl_y", "cx", "cy", "w", "h", "camera_angle_x"):
        v = meta.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | float)):
            raise UserError(f"{js}: '{key}' must be a number, got {v!r}")
    files, poses = [], []
    for i, frame in enumerate(frames):
        if not isinstance(frame, dict):
            raise UserError(f"{js}: frame {i} is not a JSON object")
        _check_distortion(js, meta, i, frame)
        p = _frame_image(root, js, i, frame)
        # the name check passed; a symlink may still lead elsewhere, which a scene may not
        if not p.resolve().is_relative_to(root.resolve()):
            raise UserError(f"{js}: frame {i} 'file_path' resolves outside the folder {root}")
        files.append(p)
        poses.append(_rigid(js, i, _frame_pose(js, i, frame)))
    if len(files) < 3:
        raise UserError(f"{js}: {len(files)} frame(s); at least 3 needed")
    small = _downscaled(root, files, factor)
    alpha: list = []
    images = imgs.load_stack(
        small or files,
        1 if small else factor,
        imgs.BACKGROUNDS[background],
        source=root,
        alpha=alpha if keep_alpha else None,
        cache_tag="transforms",
    )
    h, w = images.shape[1:3]
    # Intrinsics in the file describe its w × h (or the full-size files when it has none)
    full = (h * factor, w * factor) if not small else None
    intr = []
    for frame in frames:
        fh, fw = full or (frame.get("h", meta.get("h")), frame.get("w", meta.get("w")))
        if fh is None or fw is None:
            raise UserError(f"{js}: 'w' and 'h' are needed to use {small[0].parent.name}/")
        k = _intrinsics(js, meta, frame, int(fh), int(fw))
        intr.append(k.scaled(factor) if full else _rescale(k, h, w))
    near_file, far_file = _number(js, meta, "near"), _number(js, meta, "far")
    near = near if near is not None else near_file if near_file is not None else 2.0
    far = far if far is not None else far_file if far_file is not None else 6.0
    if not far > near:
        raise UserError(f"{root}: far ({far:g}) must be greater than near ({near:g})")
    poses = np.stack(poses).astype(np.float32)
    names = [p.relative_to(root).as_posix() for p in files]
    splits = _splits(js, meta, names, holdout_every)
    aabb_scale = meta.get("aabb_scale")
    return SceneData(
        images=images,
        poses=poses,
        intrinsics=intr,
        near=float(near),
        far=float(far),
        splits=splits,
        source=root,
        format="transforms",
        background=background,
        render_poses=poses[splits["train"]],  # the capture's own path, in order
        image_paths=files,
        extra={"factor": factor, "holdout_every": holdout_every, "aabb_scale": aabb_scale}
        | ({"alpha": alpha[0]} if alpha else {}),
    )


def _rescale(k, h: int, w: int):
    """Intrinsics of ``k`` (for its own size) for an image of ``h`` × ``w`` pixels."""

    sx, sy = w / k.width, h / k.height
    return Intrinsics(k.focal_x * sx, k.focal_y * sy, k.cx * sx, k.cy * sy, h, w)
