"""The scene's bounding box estimated from the training masks (space carving).

A point can hold density only if every training view that sees it (projects it inside the
image, in front of the camera) has foreground there; the estimate is the box of the grid points
that survive all views and are seen by at least half of them (the images say little about the
others).
It is conservative up to the grid spacing: the masks are dilated by one pixel and the box grows
by two grid cells on every side.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import UserError
from .scene import SceneData

ALPHA_THRESHOLD = 0.5 / 255.0  # foreground: alpha above half an 8-bit code value


def _dilate(mask: np.ndarray) -> np.ndarray:
    """3×3 maximum of a boolean [H, W] mask (one pixel of slack for the projection)."""
    pad = np.pad(mask, 1)
    h, w = mask.shape
    return np.logical_or.reduce([pad[i : i + h, j : j + w] for i in range(3) for j in range(3)])


def _carve(points: np.ndarray, masks, poses, intrinsics, min_seen: int) -> np.ndarray:
    """The points [m, 3] that no view carves away and ≥ ``min_seen`` views see → [k, 3]."""
    seen = np.zeros(len(points), np.int32)
    for mask, c2w, k in zip(masks, poses, intrinsics, strict=True):
        r, c = c2w[:3, :3].astype(np.float64), c2w[:3, 3].astype(np.float64)
        cam = (points - c) @ r  # world → camera (columns of R are the camera axes)
        depth = -cam[:, 2]
        front = depth > 1e-6
        with np.errstate(divide="ignore", invalid="ignore"):
            col = np.floor(k.cx + k.focal_x * cam[:, 0] / depth)
            row = np.floor(k.cy - k.focal_y * cam[:, 1] / depth)
        inside = front & (col >= 0) & (col < k.width) & (row >= 0) & (row < k.height)
        fg = np.zeros(len(points), bool)
        fg[inside] = mask[row[inside].astype(int), col[inside].astype(int)]
        keep = ~inside | fg
        points, seen = points[keep], (seen + inside)[keep]
    return points[seen >= min_seen]


def estimate_box(
    scene: SceneData, alpha: np.ndarray, resolution: int = 64, min_seen: float = 0.5
) -> np.ndarray:
    """Box [2, 3] (min, max corner) containing the foreground of all training views.

    alpha: np.ndarray  # [n_views, H, W] of the scene's views (``extra["alpha"]`` of the loader)
    resolution: grid points per axis; a first pass over the cube that holds all cameras, then a
    second pass at the same resolution over the first box (so the cell is ≈ box size / res).
    min_seen: fraction of the training views that must see a point (inside the image, in front)
    for it to count; a point few views see is unconstrained (Blender scenes frame the object
    in every view, so its points are seen by nearly all).
    Raises ``UserError`` when the masks carve everything away (no alpha, or all background).

    Example::

        scene = load_blender("nerf_synthetic/lego", factor=8, keep_alpha=True)
        estimate_box(scene, scene.extra["alpha"])  # ≈ [[-0.67, -1.16, -0.37], [0.68, 1.2, 1.04]]
    """
    idx = scene.splits["train"]
    if alpha[idx].min() >= 1.0:
        raise UserError(
            f"data.aabb: estimate: {scene.source} has no transparent pixels in its training "
            "views (needs RGBA images with the background at alpha 0)"
        )
    masks = [_dilate(a > ALPHA_THRESHOLD) for a in alpha[idx]]
    poses, intr = scene.poses[idx], [scene.intrinsics[i] for i in idx]
    radius = float(np.linalg.norm(poses[:, :3, 3], axis=-1).max())
    lo, hi = np.full(3, -radius), np.full(3, radius)
    for _ in range(2):
        axes = [np.linspace(lo[i], hi[i], resolution) for i in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        kept = _carve(grid, masks, poses, intr, math.ceil(min_seen * len(idx)))
        if not len(kept):
            raise UserError(
                f"data.aabb: estimate: the masks of {scene.source} leave no foreground "
                "(the images need an alpha channel with the object in it)"
            )
        cell = (hi - lo) / (resolution - 1)
        lo, hi = kept.min(0) - 2 * cell, kept.max(0) + 2 * cell
    return np.stack([lo, hi]).astype(np.float32)
