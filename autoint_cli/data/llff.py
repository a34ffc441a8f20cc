"""LLFF forward-facing scenes: ``poses_bounds.npy`` + ``images/`` (and ``images_<factor>/``).

A line-by-line port of the semantics of NeRF's ``load_llff.py`` (itself following LLFF):

- each row of ``poses_bounds.npy`` is 17 numbers: a 3×5 matrix (row-major) whose columns are
  the camera's [down, right, back] axes, its centre, and (H, W, focal) at full resolution,
  followed by the near and far scene depth of that view;
- images come from ``images_<factor>/`` when it exists, otherwise ``images/`` (else the smallest
  ``images_<f>/``, f dividing ``factor``) is area-downscaled the rest of the way to ``factor``;
  H and W are those of the loaded images and focal is divided by ``factor``;
- the axes become [right, up, back] (OpenGL), i.e. columns (c1, −c0, c2);
- translations and bounds are scaled by ``1 / (min(bounds) · bd_factor)`` (bd_factor 0.75), so
  the nearest content sits at depth ≥ 1/0.75 — beyond the NDC near plane at 1;
- poses are recentred on their average pose (``recenter``), or ``spherify``-ed;
- the render path is NeRF's 120-frame, 2-rotation spiral; test = every ``llffhold``-th image
  (0, 8, 16, …) and val = test, train = the rest; NDC (near 0, far 1) unless ``ndc=False``
  (then NeRF's near = 0.9·min(bounds), far = max(bounds)).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import UserError
from ..fileio import read_json
from . import images as imgs
from .scene import Intrinsics, SceneData, require_finite, require_folder


def normalize(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x)


def viewmatrix(z: np.ndarray, up: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """[3, 4] camera-to-world with back axis ``z``, approximately ``up``, centre ``pos``."""
    vec2 = normalize(z)
    vec0 = normalize(np.cross(up, vec2))
    vec1 = normalize(np.cross(vec2, vec0))
    return np.stack([vec0, vec1, vec2, pos], 1)


def poses_avg(poses: np.ndarray) -> np.ndarray:
    """Average pose [3, 5] of [n, 3, 5] poses (mean centre, summed back and up axes)."""
    hwf = poses[0, :3, -1:]
    center = poses[:, :3, 3].mean(0)
    vec2 = normalize(poses[:, :3, 2].sum(0))
    up = poses[:, :3, 1].sum(0)
    return np.concatenate([viewmatrix(vec2, up, center), hwf], 1)


def _to44(p: np.ndarray) -> np.ndarray:
    out = np.tile(np.eye(4), (p.shape[0], 1, 1))
    out[:, :3, :4] = p[:, :3, :4]
    return out


def recenter_poses(poses: np.ndarray) -> np.ndarray:
    """Express [n, 3, 5] poses in the frame of their average pose (hwf column kept)."""
    out = poses.copy()
    c2w = _to44(poses_avg(poses)[None])[0]
    out[:, :3, :4] = (np.linalg.inv(c2w) @ _to44(poses))[:, :3, :4]
    return out


def render_path_spiral(c2w, up, rads, focal, zrate, rots, n):
    """NeRF's spiral: ``n`` poses [3, 5] around ``c2w`` looking at depth ``focal``."""
    rads = np.array(list(rads) + [1.0])
    hwf = c2w[:, 4:5]
    out = []
    for theta in np.linspace(0.0, 2.0 * np.pi * rots, n + 1)[:-1]:
        c = c2w[:3, :4] @ (
            np.array([np.cos(theta), -np.sin(theta), -np.sin(theta * zrate), 1.0]) * rads
        )
        z = normalize(c - c2w[:3, :4] @ np.array([0, 0, -focal, 1.0]))
        out.append(np.concatenate([viewmatrix(z, up, c), hwf], 1))
    return np.stack(out)


def spiral_path(poses: np.ndarray, bds: np.ndarray, n_views: int = 120, n_rots: int = 2):
    """NeRF's forward-facing render path from (recentred) [n, 3, 5] poses and [n, 2] bounds."""
    c2w = poses_avg(poses)
    up = normalize(poses[:, :3, 1].sum(0))
    close_depth, inf_depth = bds.min() * 0.9, bds.max() * 5.0
    dt = 0.75
    focal = 1.0 / ((1.0 - dt) / close_depth + dt / inf_depth)  # focus depth, disparity-weighted
    rads = np.percentile(np.abs(poses[:, :3, 3]), 90, 0)
    return render_path_spiral(c2w, up, rads, focal, zrate=0.5, rots=n_rots, n=n_views)


def spherify_poses(poses: np.ndarray, bds: np.ndarray):
    """NeRF's ``spherify_poses``: centre on the point nearest all optical axes, scale the mean
    camera distance to 1; returns (poses [n,3,5], render_poses [120,3,5], bds)."""
    rays_d = poses[:, :3, 2:3]
    rays_o = poses[:, :3, 3:4]
    a_i = np.eye(3) - rays_d * np.transpose(rays_d, [0, 2, 1])
    b_i = -a_i @ rays_o
    center = np.squeeze(-np.linalg.inv((np.transpose(a_i, [0, 2, 1]) @ a_i).mean(0)) @ b_i.mean(0))
    up = (poses[:, :3, 3] - center).mean(0)
    vec0 = normalize(up)
    vec1 = normalize(np.cross([0.1, 0.2, 0.3], vec0))
    vec2 = normalize(np.cross(vec0, vec1))
    c2w = np.stack([vec1, vec2, vec0, center], 1)
    reset = np.linalg.inv(_to44(c2w[None]))[0] @ _to44(poses)
    rad = np.sqrt(np.mean(np.sum(np.square(reset[:, :3, 3]), -1)))
    sc = 1.0 / rad
    reset[:, :3, 3] *= sc
    bds = bds * sc
    rad *= sc
    zh = np.mean(reset[:, :3, 3], 0)[2]
    radcircle = np.sqrt(rad**2 - zh**2)
    new = []
    for th in np.linspace(0.0, 2.0 * np.pi, 120):
        camorigin = np.array([radcircle * np.cos(th), radcircle * np.sin(th), zh])
        vec2 = normalize(camorigin)
        vec0 = normalize(np.cross(vec2, np.array([0, 0, -1.0])))
        vec1 = normalize(np.cross(vec2, vec0))
        new.append(np.stack([vec0, vec1, vec2, camorigin], 1))
    hwf = poses[0, :3, -1:]
    new = np.concatenate([np.stack(new), np.broadcast_to(hwf, (120, 3, 1))], -1)
    reset = np.concatenate([reset[:, :3, :4], np.broadcast_to(hwf, (len(poses), 3, 1))], -1)
    return reset, new, bds


def read_poses_bounds(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Raw (poses [n, 3, 5] in LLFF [down, right, back] axes, bounds [n, 2]) from the file."""
    if not path.is_file():
        raise UserError(f"{path}: file not found (an LLFF scene needs poses_bounds.npy)")
    with open(path, "rb") as f:
        magic = f.read(6)
    if magic != b"\x93NUMPY":  # np.load would call a text file "pickled data"
        raise UserError(f"{path}: not a NumPy .npy file (no .npy header)")
    try:
        arr = np.load(path, allow_pickle=False)
    except Exception as e:
        raise UserError(f"{path}: cannot read as a .npy array ({e})") from None
    if arr.dtype.names is not None or arr.dtype.kind not in "fiu":
        raise UserError(f"{path}: holds {arr.dtype} values, expected numbers (float)")
    if arr.ndim != 2 or arr.shape[1] != 17 or arr.shape[0] == 0:
        raise UserError(
            f"{path}: shape {arr.shape}, expected [n_images, 17] (3x5 pose + 2 bounds per row)"
        )
    arr = arr.astype(np.float64)
    require_finite(path, arr, "poses/bounds array")
    bds = arr[:, 15:17]
    if (bds <= 0).any():
        raise UserError(f"{path}: bounds must be positive depths, got min {bds.min():g}")
    poses = arr[:, :15].reshape(-1, 3, 5)
    # a camera rotation has determinant ±1 (LLFF's [down, right, back] axes: -1 or +1 by
    # convention); all-zero or scaled poses would only surface later as a "diverged" run
    det = np.linalg.det(poses[:, :, :3])
    bad = np.flatnonzero(np.abs(np.abs(det) - 1) > 1e-2)
    if bad.size:
        i = int(bad[0])
        raise UserError(
            f"{path}: pose {i} is not a rotation (determinant {det[i]:.3g}, expected ±1): "
            "degenerate camera poses (re-run the pose estimation)"
        )
    return poses, bds


def _image_files(root: Path, factor: int, n_poses: int, npy: Path) -> tuple[list[Path], int]:
    """(files, resize factor still to apply): ``images_<factor>/`` as is, else ``images/``, else
    the smallest ``images_<f>/`` that ``factor`` is a multiple of (the LLFF release's fern has
    only images_4 and images_8: factor 16 is images_8 ÷ 2)."""
    small = root / f"images_{factor}"
    coarser = [f for f in range(factor // 2, 1, -1) if factor % f == 0]
    coarser = [root / f"images_{f}" for f in coarser if (root / f"images_{f}").is_dir()]
    if factor != 1 and small.is_dir():
        folder, resize = small, 1
    elif (root / "images").is_dir():
        folder, resize = root / "images", factor
    elif coarser:
        folder, resize = coarser[0], factor // int(coarser[0].name.split("_")[1])
    else:
        raise UserError(f"{root}: no images/ or images_{factor}/ folder")
    files = imgs.list_images(folder)
    if len(files) != n_poses:
        raise UserError(
            f"{folder}: {len(files)} images but {npy.name} has {n_poses} poses (they must match)"
        )
    return files, resize


def _scene_info(root: Path) -> dict:
    """Optional ``autoint_scene.json`` (written by ``autoint make-scene``): background and
    bounding box in the *original* world frame (before rescaling and recentring)."""

    p = root / "autoint_scene.json"
    if not p.is_file():
        return {}
    info = read_json(p)
    if "bounding_box" in info:
        try:
            info["bounding_box"] = np.asarray(info["bounding_box"], np.float32).reshape(2, 3)
        except (TypeError, ValueError):
            raise UserError(f"{p}: 'bounding_box' must be [[x, y, z], [x, y, z]]") from None
    return info


def _transform_box(box: np.ndarray | None, m: np.ndarray) -> np.ndarray | None:
    """Axis-aligned box [2, 3] enclosing ``box`` mapped by the 4×4 similarity ``m``."""
    if box is None:
        return None
    corners = np.array(
        [[box[i, 0], box[j, 1], box[k, 2], 1.0] for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    )
    mapped = (corners @ m.T)[:, :3]
    return np.stack([mapped.min(0), mapped.max(0)]).astype(np.float32)


def load_llff(
    path: str | Path,
    factor: int = 8,
    ndc: bool | None = None,
    recenter: bool = True,
    bd_factor: float | None = 0.75,
    spherify: bool | None = None,
    llffhold: int = 8,
    background: str | None = None,
    near: float | None = None,
    far: float | None = None,
) -> SceneData:
    """Load an LLFF scene folder (see the module docstring for every convention).

    LLFF photos carry no alpha, so ``background`` only records the colour a renderer should put
    behind the last sample: NeRF uses none (black) for real scenes; the built-in scene records
    ``white`` in its ``autoint_scene.json``, which is read when ``background`` is None.

    ``ndc`` None means NDC unless ``spherify`` (None: False). ``near``/``far`` replace NeRF's
    non-NDC bounds, in the loaded (rescaled, recentred) units; NDC rays always span 0 to 1.

    Example::

        scene = load_llff("nerf_llff_data/fern", factor=8)
        scene.images.shape, scene.intrinsics[0].focal_x  # (20, 378, 504, 3), 407.56...
    """
    root = Path(path)
    require_folder(root)
    spherify = bool(spherify)
    if ndc and spherify:
        raise UserError(f"{root}: ndc and spherify exclude each other (a 360° capture has no NDC)")
    ndc = not spherify if ndc is None else ndc
    if ndc and (near is not None or far is not None):
        raise UserError(
            f"{root}: near/far cannot be set with NDC (rays span 0 to 1); set ndc false"
        )
    if llffhold < 0:
        raise UserError(f"{root}: holdout_every must be >= 0, got {llffhold}")
    info = _scene_info(root)
    if background is None:
        background = info.get("background", "black")
    if background not in imgs.BACKGROUNDS:
        raise UserError(f"{root}: unknown background {background!r} (white, black or none)")
    npy = root / "poses_bounds.npy"
    poses, bds = read_poses_bounds(npy)
    files, resize = _image_files(root, factor, len(poses), npy)
    # LLFF photos have no alpha; like NeRF keep RGB only.
    images = imgs.load_stack(
        files, resize, 1.0, source=root, fix=lambda im: im[..., :3], cache_tag="llff-rgb"
    )
    h, w = images.shape[1:3]
    poses[:, 0, 4], poses[:, 1, 4] = h, w
    poses[:, 2, 4] /= factor
    poses = np.concatenate([poses[:, :, 1:2], -poses[:, :, 0:1], poses[:, :, 2:]], 2)
    sc = 1.0 if bd_factor is None else 1.0 / (bds.min() * bd_factor)
    poses[:, :3, 3] *= sc
    bds = bds * sc
    # file world → loaded world (for the bounding box): scale, then the inverse average pose.
    world = np.diag([sc, sc, sc, 1.0])
    if recenter:
        world = np.linalg.inv(_to44(poses_avg(poses)[None])[0]) @ world
        poses = recenter_poses(poses)
    if spherify:  # ndc is False: a 360° capture has no single forward direction
        poses, render, bds = spherify_poses(poses, bds)
    else:
        render = spiral_path(poses, bds)
    n = len(poses)
    test = np.arange(n)[::llffhold] if llffhold > 0 else np.array([], np.int64)
    train = np.array([i for i in range(n) if i not in set(test.tolist())], np.int64)
    focal = float(poses[0, 2, 4])
    intr = [Intrinsics(focal, focal, 0.5 * w, 0.5 * h, h, w) for _ in range(n)]
    if ndc:
        near, far = 0.0, 1.0
    else:
        near = float(bds.min() * 0.9) if near is None else float(near)
        far = float(bds.max()) if far is None else float(far)
    if not far > near:
        raise UserError(f"{root}: far ({far:g}) must be greater than near ({near:g})")
    return SceneData(
        images=images,
        poses=_to44(poses).astype(np.float32),
        intrinsics=intr,
        near=near,
        far=far,
        splits={"train": train, "val": test.astype(np.int64), "test": test.astype(np.int64)},
        source=root,
        format="llff",
        background=background,
        ndc=ndc,
        ndc_near=1.0,
        render_poses=_to44(render).astype(np.float32),
        bounds=bds.astype(np.float32),
        bounding_box=None if spherify else _transform_box(info.get("bounding_box"), world),
        image_paths=files,
        extra={
            "factor": factor,
            "scale": sc,
            "world_from_file": world,
            "spherify": spherify,
            "llffhold": llffhold,
        },
    )
