"""Compare the camera poses of two LLFF folders (e.g. ``autoint process-data`` output against a
published ``poses_bounds.npy``) after a similarity (Umeyama) alignment of the camera centres.

Prints the camera-centre error as % of the extent of the reference cameras (the largest distance
between two of them), the relative rotation error in degrees, and the focal error in %, the
processed focal scaled to the reference's resolution (its hwf is often for the full-size photos
while the processed images are downscaled: ``--pixel-scale``, default the width ratio rounded to
an integer, as undistortion trims a few pixels).

Views are matched by image file name when the processed images carry the reference's names
(any images*/ folder of the reference), else by sorted order.

Usage: .venv/bin/python scripts/check_poses.py PROCESSED_LLFF_DIR PUBLISHED_LLFF_DIR
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from autoint_cli.data.colmap import umeyama  # noqa: E402
from autoint_cli.data.images import list_images  # noqa: E402
from autoint_cli.data.llff import read_poses_bounds  # noqa: E402


def camera_to_world(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """LLFF [n, 3, 5] ([down, right, back, centre, hwf]) → (rotations [n, 3, 3] with OpenGL
    columns right, up, back; centres [n, 3])."""
    r = np.stack([poses[:, :, 1], -poses[:, :, 0], poses[:, :, 2]], -1)
    return r, poses[:, :, 3]


def _names(folder: Path) -> list[str]:
    sub = folder / "images"
    return [p.name for p in list_images(sub)] if sub.is_dir() else []


def match(proc: Path, ref: Path, n_proc: int, n_ref: int) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays (processed, reference) of the views both folders hold."""
    names = _names(proc)
    for sub in sorted(ref.glob("images*")):
        ref_names = [p.name for p in list_images(sub)] if sub.is_dir() else []
        if len(ref_names) == n_ref and names and set(names) <= set(ref_names):
            return np.arange(len(names)), np.array([ref_names.index(n) for n in names])
    if n_proc != n_ref:
        sys.exit(f"check_poses: {n_proc} vs {n_ref} views and no shared image names to match")
    return np.arange(n_proc), np.arange(n_ref)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("processed", type=Path)
    ap.add_argument("published", type=Path)
    ap.add_argument("--pixel-scale", type=float, help="reference pixels per processed pixel")
    args = ap.parse_args(argv)
    p_proc, _ = read_poses_bounds(args.processed / "poses_bounds.npy")
    p_ref, _ = read_poses_bounds(args.published / "poses_bounds.npy")
    i_proc, i_ref = match(args.processed, args.published, len(p_proc), len(p_ref))
    r_proc, c_proc = camera_to_world(p_proc[i_proc])
    r_ref, c_ref = camera_to_world(p_ref[i_ref])
    s, rot, t = umeyama(c_proc, c_ref)
    aligned = s * c_proc @ rot.T + t
    extent = max(np.linalg.norm(a - b) for a in c_ref for b in c_ref)
    centre_err = np.linalg.norm(aligned - c_ref, axis=1) / extent * 100
    rel = np.einsum("nji,njk->nik", r_ref, rot @ r_proc)  # R_ref^T (R R_proc), per view
    angle = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    scale = args.pixel_scale or round(p_ref[0, 1, 4] / p_proc[0, 1, 4])
    focal_err = (p_proc[0, 2, 4] * scale / p_ref[0, 2, 4] - 1) * 100
    print(f"views compared: {len(i_proc)} (reference has {len(p_ref)})")
    print(
        f"camera centre error: mean {centre_err.mean():.3f} %, max {centre_err.max():.3f} % "
        f"of the camera extent ({extent:.4g} reference units)"
    )
    print(f"rotation error: mean {angle.mean():.3f} deg, max {angle.max():.3f} deg")
    print(
        f"focal error: {focal_err:+.2f} % ({p_proc[0, 2, 4]:.2f} px x {scale:g} vs "
        f"{p_ref[0, 2, 4]:.2f} px)"
    )
    return 0


if __name__ == "__main__":
    from autoint_cli.errors import UserError

    try:
        sys.exit(main())
    except UserError as e:
        sys.exit(f"check_poses: error: {e}")
