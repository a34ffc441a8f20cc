"""NeRF-synthetic ("Blender") scenes: ``transforms_{train,val,test}.json`` + RGBA PNGs.

Semantics follow NeRF's ``load_blender_data``: ``focal = 0.5·W / tan(0.5·camera_angle_x)``,
``transform_matrix`` is camera-to-world in OpenGL axes, near = 2, far = 6, and ``file_path``
gets ``.png`` appended when it has no extension. Per-frame (or top-level) ``fl_x, fl_y, cx, cy,
w, h`` — the instant-ngp/nerfstudio extension — override ``camera_angle_x`` when present.
Differences from NeRF, on purpose: compositing happens *before* area downscaling (see
:func:`autoint_cli.data.images.prepare`), and any integer factor that divides the size works.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..fileio import read_json
from . import images as imgs
from .scene import Intrinsics, SceneData, require_finite, require_folder

SPLITS = ("train", "val", "test")


def _frame_image(root: Path, js: Path, i: int, frame: dict) -> Path:
    fp = frame.get("file_path")
    if not isinstance(fp, str):
        raise UserError(f"{js}: frame {i} has no 'file_path' string")
    # A transforms file may come from anywhere: its paths must name files of this scene, not
    # of the machine (absolute, or climbing out with ".."). Checked on the normalised name, so
    # a symlink the scene's owner put inside the folder still works.
    if os.path.isabs(fp) or os.path.normpath(fp).split(os.sep)[0] == "..":
        raise UserError(
            f"{js}: frame {i} 'file_path' {fp!r} points outside the scene folder {root}"
        )
    p = root / fp
    try:
        # NeRF appends ".png"; datasets written by other tools often store the extension.
        if not (p.suffix.lower() in imgs.IMAGE_EXTENSIONS and p.is_file()):
            p = p.with_name(p.name + ".png")
        found = p.is_file()
    except OSError as e:  # a name too long for the filesystem, a permission on the way
        raise UserError(f"{js}: frame {i} 'file_path': {e.strerror}") from None
    if not found:
        raise UserError(f"{p}: image file not found (frame {i} of {js.name})")
    return p


def _frame_pose(js: Path, i: int, frame: dict) -> np.ndarray:
    try:
        m = np.asarray(frame["transform_matrix"], dtype=np.float64)
    except KeyError:
        raise UserError(f"{js}: frame {i} has no 'transform_matrix'") from None
    except (TypeError, ValueError):
        raise UserError(f"{js}: frame {i} 'transform_matrix' is not a numeric matrix") from None
    if m.shape == (3, 4):
        m = np.vstack([m, [0, 0, 0, 1]])
    if m.shape != (4, 4):
        raise UserError(f"{js}: frame {i} 'transform_matrix' has shape {m.shape}, expected 4x4")
    require_finite(js, m, f"frame {i} 'transform_matrix'")
    return m


def _box(js: Path, value) -> np.ndarray:
    """The file's ``bounding_box``: [[xmin, ymin, zmin], [xmax, ymax, zmax]] → [2, 3]."""
    try:
        box = np.asarray(value, np.float64)
    except (TypeError, ValueError):
        box = None
    if box is None or box.dtype.kind not in "fiu" or box.size != 6:
        raise UserError(
            f"{js}: 'bounding_box' must be [[xmin, ymin, zmin], [xmax, ymax, zmax]], "
            f"got {str(value)[:60]}"
        )
    box = box.reshape(2, 3)
    require_finite(js, box, "'bounding_box'")
    if (box[0] >= box[1]).any():
        raise UserError(f"{js}: 'bounding_box' min corner must be below max corner on every axis")
    return box.astype(np.float32)


def _intrinsics(js: Path, meta: dict, frame: dict, h: int, w: int) -> Intrinsics:
    """Full-resolution intrinsics of one frame for an image of h × w pixels."""
    get = lambda k: frame.get(k, meta.get(k))  # noqa: E731 — frame keys override the file's

    def number(key: str) -> float:
        value = get(key)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise UserError(f"{js}: '{key}' must be a number, got {value!r}")
        return float(value)

    def size(key: str, default: int) -> float:
        if get(key) is None:
            return float(default)
        value = number(key)
        if not 0 < value < float("inf"):
            raise UserError(f"{js}: '{key}' must be an image size in pixels > 0, got {value:g}")
        return value

    fw, fh = size("w", w), size("h", h)
    sx, sy = w / fw, h / fh  # rescale when the file describes another resolution

    def angle(key: str) -> float:
        a = number(key)
        if not 0 < a < math.pi:
            raise UserError(f"{js}: '{key}' must be a field of view in (0, π) radians, got {a:g}")
        return a

    if get("fl_x") is not None:
        fx = number("fl_x") * sx
        fy = number("fl_y") * sy if get("fl_y") is not None else fx * sy / sx
    elif get("camera_angle_x") is not None:
        fx = 0.5 * w / math.tan(0.5 * angle("camera_angle_x"))
        ay = get("camera_angle_y")
        fy = 0.5 * h / math.tan(0.5 * angle("camera_angle_y")) if ay is not None else fx
    else:
        raise UserError(f"{js}: missing 'camera_angle_x' (or 'fl_x') — the focal length is unknown")
    cx = number("cx") * sx if get("cx") is not None else 0.5 * w
    cy = number("cy") * sy if get("cy") is not None else 0.5 * h
    vals = (fx, fy, cx, cy)
    if not all(math.isfinite(v) for v in vals) or fx <= 0 or fy <= 0:
        raise UserError(f"{js}: camera intrinsics {vals} are not finite positive numbers")
    return Intrinsics(fx, fy, cx, cy, h, w)


def pose_spherical(theta_deg: float, phi_deg: float, radius: float) -> np.ndarray:
    """NeRF's orbit camera: azimuth ``theta``, elevation ``phi`` (degrees), looking at the
    origin from distance ``radius``, z up. Returns float64 [4, 4] camera-to-world."""
    t = np.eye(4)
    t[2, 3] = radius
    ph, th = math.radians(phi_deg), math.radians(theta_deg)
    rot_phi = np.array(
        [[1, 0, 0, 0], [0, math.cos(ph), -math.sin(ph), 0], [0, math.sin(ph), math.cos(ph), 0]]
        + [[0, 0, 0, 1]]
    )
    rot_theta = np.array(
        [[math.cos(th), 0, -math.sin(th), 0], [0, 1, 0, 0], [math.sin(th), 0, math.cos(th), 0]]
        + [[0, 0, 0, 1]]
    )
    swap = np.array([[-1, 0, 0, 0], [0, 0, 1, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]])
    return swap @ rot_theta @ rot_phi @ t


def orbit_poses(radius: float, n: int = 40, elevation: float = -30.0) -> np.ndarray:
    """NeRF's Blender render path: ``n`` views at azimuths linspace(−180, 180, n+1)[:-1]."""
    angles = np.linspace(-180.0, 180.0, n + 1)[:-1]
    return np.stack([pose_spherical(a, elevation, radius) for a in angles]).astype(np.float32)


def load_blender(
    path: str | Path,
    factor: int = 1,
    background: str = "white",
    near: float = 2.0,
    far: float = 6.0,
    splits: tuple[str, ...] = SPLITS,
    eval_every: int = 1,
    keep_alpha: bool = False,
) -> SceneData:
    """Load a NeRF-synthetic scene folder.

    Args:
        path: folder holding ``transforms_<split>.json`` and the images they name.
        factor: integer downscale (800 → 400 with 2, → 100 with 8), area filter.
        background: ``"white"`` (NeRF convention), ``"black"``, or ``"none"`` (keep RGBA).
        near, far: ray bounds (NeRF: 2 and 6).
        splits: which splits to load; each needs its JSON file.
        eval_every: keep every k-th view of ``val``/``test`` (NeRF's ``testskip``) for quick
            evaluation; ``train`` is always complete.
        keep_alpha: also keep the downscaled alpha of every view as ``extra["alpha"]``
            [n, H, W] float32 (for estimating the scene's box from the masks).

    Example::

        scene = load_blender("nerf_synthetic/lego", factor=8)
        scene.images.shape  # (400, 100, 100, 3)
    """
    root = Path(path)
    require_folder(root)
    if background not in imgs.BACKGROUNDS:
        raise UserError(f"{root}: unknown background {background!r} (white, black or none)")
    if eval_every < 1:
        raise UserError(f"{root}: eval_every must be >= 1, got {eval_every}")
    if not far > near:
        raise UserError(f"{root}: far ({far:g}) must be greater than near ({near:g})")
    files, poses, metas, index = [], [], [], {}
    bounding_box = None
    for split in splits:
        js = root / f"transforms_{split}.json"
        if not js.is_file():
            single = (root / "transforms.json").is_file()  # nerfstudio's layout, not Blender's
            hint = (
                f"; {root} holds one transforms.json: set data.format=transforms" if single else ""
            )
            raise UserError(f"{js}: split file not found (needed for the '{split}' split){hint}")
        meta = read_json(js)
        frames = meta.get("frames")
        if not isinstance(frames, list) or not frames:
            raise UserError(f"{js}: no 'frames' list (or it is empty)")
        has_focal = "camera_angle_x" in meta or "fl_x" in meta
        if not has_focal and not all(isinstance(f, dict) and "fl_x" in f for f in frames):
            raise UserError(f"{js}: missing 'camera_angle_x' (the horizontal field of view)")
        if "bounding_box" in meta:
            bounding_box = _box(js, meta["bounding_box"])
        step = 1 if split == "train" else eval_every
        start = len(files)
        for i, frame in list(enumerate(frames))[::step]:
            if not isinstance(frame, dict):
                raise UserError(f"{js}: frame {i} is not a JSON object")
            files.append(_frame_image(root, js, i, frame))
            poses.append(_frame_pose(js, i, frame))
            metas.append((js, meta, frame))
        index[split] = np.arange(start, len(files), dtype=np.int64)
    alpha: list = []
    images = imgs.load_stack(
        files,
        factor,
        imgs.BACKGROUNDS[background],
        source=root,
        alpha=alpha if keep_alpha else None,
        cache_tag="blender",
    )
    h, w = images.shape[1] * factor, images.shape[2] * factor
    intr = [_intrinsics(js, meta, fr, h, w).scaled(factor) for js, meta, fr in metas]
    poses = np.stack(poses).astype(np.float32)
    train_poses = poses[index["train"]] if "train" in index else poses
    radius = float(np.median(np.linalg.norm(train_poses[:, :3, 3], axis=-1)))
    return SceneData(
        images=images,
        poses=poses,
        intrinsics=intr,
        near=float(near),
        far=float(far),
        splits=index,
        source=root,
        format="blender",
        background=background,
        render_poses=orbit_poses(radius),
        bounding_box=bounding_box,
        image_paths=files,
        extra={"factor": factor, "eval_every": eval_every} | ({"alpha": alpha[0]} if alpha else {}),
    )
