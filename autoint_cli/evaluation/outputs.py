"""Images an evaluation writes to look at (``autoint eval --save-images``), per view.

For a view named ``r_12`` (`views.view_name`) the folder gets four 8-bit PNGs:

- ``r_12_gt.png``: the ground truth [H, W, 3];
- ``r_12_pred.png``: the render [H, W, 3], clipped to [0, 1] as the metrics see it;
- ``r_12_error.png``: a heat map [H, W, 3] of the per-pixel error |pred − gt| averaged over
  the three channels, through matplotlib's ``inferno`` colormap on the fixed scale
  0 … `ERROR_SCALE` (black: no error; pale yellow: a mean channel error of 0.25 or more,
  i.e. a quarter of the colour range). The scale is the same for every view, run and scene,
  so heat maps can be compared side by side;
- ``r_12_strip.png``: the three side by side, labelled, with the error's colour scale and the
  view's PSNR, small views enlarged (nearest) to a judgeable size (`strips.labelled_strip`).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..fileio import to_uint8, write_png
from ..metrics import psnr
from .strips import labelled_strip

ERROR_SCALE = 0.25  # mean |pred − gt| over channels shown at the top of the colormap
COLORMAP = "inferno"
KINDS = ("gt", "pred", "error", "strip")


def error_map(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """|pred − gt| averaged over channels: [H, W] float32 (pred clipped to [0, 1] first)."""
    return np.abs(np.clip(pred, 0, 1) - gt).mean(-1).astype(np.float32)


def colormap_table() -> np.ndarray:
    """The heat map's 256 colours [256, 3] uint8, for error 0 … `ERROR_SCALE` in equal steps."""
    from matplotlib import colormaps

    return to_uint8(colormaps[COLORMAP](np.linspace(0.0, 1.0, 256))[:, :3])


def heat_map(error: np.ndarray) -> np.ndarray:
    """An error map [H, W] as colours [H, W, 3] uint8 on the fixed scale (see module doc)."""
    index = np.rint(np.clip(error / ERROR_SCALE, 0.0, 1.0) * 255).astype(np.int64)
    return colormap_table()[index]


def safe_name(name: str) -> str:
    """A view name usable as a file name (anything but letters, digits, ``._-`` → ``_``)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", name) or "view"


def image_paths(folder: Path, name: str) -> dict[str, Path]:
    """Where `save_view_images` writes each of `KINDS` for the view ``name``."""
    stem = safe_name(name)
    return {kind: Path(folder) / f"{stem}_{kind}.png" for kind in KINDS}


def save_view_images(folder: Path, name: str, pred: np.ndarray, gt: np.ndarray) -> dict:
    """Write the four PNGs of one view (pred, gt: [H, W, 3] float in [0, 1]); their paths."""
    paths = image_paths(folder, name)
    gt8, pred8 = to_uint8(gt[..., :3]), to_uint8(np.clip(pred, 0, 1))
    heat = heat_map(error_map(pred, gt[..., :3]))
    write_png(paths["gt"], gt8)
    write_png(paths["pred"], pred8)
    write_png(paths["error"], heat)
    score = psnr(np.clip(pred, 0, 1), gt[..., :3])
    write_png(
        paths["strip"], labelled_strip(gt8, pred8, heat, score, ERROR_SCALE, colormap_table())
    )
    return paths
