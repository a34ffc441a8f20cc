"""DeepVoxels scenes: ``intrinsics.txt``, ``pose/*.txt`` (4×4 camera-to-world, OpenCV axes) and
``rgb/*.png``.

``intrinsics.txt`` (as in the DeepVoxels release and NeRF's ``load_dv_data``)::

    f cx cy [0]          # pixels, for an image of `height` × `width`
    bx by bz             # grid barycentre (unused)
    near_plane           # (unused: near/far follow NeRF, below)
    scale                # (unused)
    height width
    [world2cam]          # optional 0/1: poses are world-to-camera when 1

Poses are flipped from OpenCV (x right, y down, z forward) to OpenGL with diag(1, −1, −1, 1).
Intrinsics are rescaled to the images' actual size (NeRF: ``f · H_img / height``). near/far are
NeRF's: mean camera distance from the origin ∓ 1.

Two layouts: a single scene folder (the AutoInt layout), split into train/val by a *seeded*
permutation (the official code's split is unseeded), test = val; or a folder with ``train/``,
``validation/`` and ``test/`` sub-folders (optionally ``<split>/<scene>/``, the release layout).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import UserError
from . import images as imgs
from .scene import Intrinsics, SceneData, require_finite, require_folder

OPENCV_TO_OPENGL = np.diag([1.0, -1.0, -1.0, 1.0])


def read_intrinsics(path: Path) -> dict:
    """Parse ``intrinsics.txt`` into f, cx, cy, height, width, world2cam."""
    if not path.is_file():
        raise UserError(f"{path}: file not found (a DeepVoxels scene needs intrinsics.txt)")
    lines = [ln.split() for ln in path.read_text().splitlines() if ln.strip()]
    try:
        f, cx, cy = (float(v) for v in lines[0][:3])
        height, width = (float(v) for v in lines[4][:2])
        world2cam = len(lines) > 5 and bool(int(float(lines[5][0])))
    except (IndexError, ValueError):
        raise UserError(
            f"{path}: expected 'f cx cy', barycentre, near plane, scale, 'height width' lines"
        ) from None
    vals = np.array([f, cx, cy, height, width])
    require_finite(path, vals, "intrinsics")
    if f <= 0 or height <= 0 or width <= 0:
        raise UserError(f"{path}: focal length and image size must be positive")
    return dict(f=f, cx=cx, cy=cy, height=height, width=width, world2cam=world2cam)


def read_pose(path: Path, world2cam: bool) -> np.ndarray:
    """One pose file → [4, 4] OpenGL camera-to-world (float64)."""
    try:
        m = np.array([float(v) for v in path.read_text().split()])
    except ValueError:
        raise UserError(f"{path}: pose file holds non-numeric values") from None
    if m.size != 16:
        raise UserError(f"{path}: {m.size} numbers, expected 16 (a 4x4 matrix)")
    m = m.reshape(4, 4)
    require_finite(path, m, "pose")
    if world2cam:
        m = np.linalg.inv(m)
    return m @ OPENCV_TO_OPENGL


def _read_folder(folder: Path):
    """(image files, poses [n,4,4], intrinsics dict) of one DeepVoxels folder."""
    intr = read_intrinsics(folder / "intrinsics.txt")
    for sub in ("pose", "rgb"):
        if not (folder / sub).is_dir():
            raise UserError(f"{folder / sub}: folder not found (a DeepVoxels scene needs {sub}/)")
    pose_files = sorted((folder / "pose").glob("*.txt"))
    files = imgs.list_images(folder / "rgb")
    if len(files) != len(pose_files) or not files:
        raise UserError(
            f"{folder / 'rgb'}: {len(files)} images but {folder / 'pose'} has "
            f"{len(pose_files)} pose files (they must match, and not be empty)"
        )
    poses = np.stack([read_pose(p, intr["world2cam"]) for p in pose_files])
    return files, poses, intr


def _split_folders(root: Path, scene: str | None) -> dict[str, Path] | None:
    names = {"train": "train", "val": "validation", "test": "test"}
    out = {}
    for split, name in names.items():
        for cand in (root / name / scene if scene else None, root / name, root / split):
            if cand is not None and (cand / "intrinsics.txt").is_file():
                out[split] = cand
                break
    return out or None


def load_deepvoxels(
    path: str | Path,
    factor: int = 1,
    background: str = "white",
    scene: str | None = None,
    seed: int = 0,
    train_fraction: float = 0.5,
    near: float | None = None,
    far: float | None = None,
) -> SceneData:
    """Load a DeepVoxels scene (see the module docstring for layouts and conventions).

    Example::

        scene = load_deepvoxels("synthetic_scenes/train/greek", seed=0)
        scene.splits["train"].size  # half of the views
    """
    root = Path(path)
    require_folder(root)
    if background not in imgs.BACKGROUNDS:
        raise UserError(f"{root}: unknown background {background!r} (white, black or none)")
    if (root / "intrinsics.txt").is_file():
        files, poses, intr = _read_folder(root)
        rng = np.random.default_rng(seed)
        perm = rng.permutation(len(files))
        n_train = max(1, min(len(files) - 1, round(train_fraction * len(files))))
        val = np.sort(perm[n_train:])
        splits = {"train": np.sort(perm[:n_train]), "val": val, "test": val}
        intrs = [intr] * len(files)
    else:
        folders = _split_folders(root, scene)
        if folders is None or "train" not in folders:
            raise UserError(
                f"{root}: not a DeepVoxels scene (no intrinsics.txt here or in train/"
                + (f"{scene}/" if scene else "")
                + ")"
            )
        files, poses, intrs, splits = [], [], [], {}
        for split, folder in folders.items():
            f, p, k = _read_folder(folder)
            splits[split] = np.arange(len(files), len(files) + len(f))
            files += f
            poses.append(p)
            intrs += [k] * len(f)
        poses = np.concatenate(poses)
        splits.setdefault("val", splits.get("test", splits["train"][:0]))
        splits.setdefault("test", splits["val"])
    images = imgs.load_stack(
        files, factor, imgs.BACKGROUNDS[background], source=root, cache_tag="deepvoxels"
    )
    h, w = images.shape[1] * factor, images.shape[2] * factor
    intrinsics = []
    for k in intrs:
        sx, sy = w / k["width"], h / k["height"]
        full = Intrinsics(k["f"] * sy, k["f"] * sy, k["cx"] * sx, k["cy"] * sy, h, w)
        intrinsics.append(full.scaled(factor))
    hemi_r = float(np.mean(np.linalg.norm(poses[splits["train"], :3, 3], axis=-1)))
    return SceneData(
        images=images,
        poses=poses.astype(np.float32),
        intrinsics=intrinsics,
        near=float(hemi_r - 1.0 if near is None else near),
        far=float(hemi_r + 1.0 if far is None else far),
        splits={k: np.asarray(v, np.int64) for k, v in splits.items()},
        source=root,
        format="deepvoxels",
        background=background,
        image_paths=list(files),
        extra={"factor": factor, "seed": seed},
    )
