"""Writing renders: PNG (imageio), depth as EXR (OpenImageIO) and as a coloured PNG
(matplotlib colormap), MP4 (imageio-ffmpeg). Every file is written atomically: to a temporary
name in the target folder, then renamed, so an interrupted run never leaves half a file."""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from .config import write_atomic
from .data.images import openimageio, to_uint8


def write_png(path: Path, img: np.ndarray) -> None:
    """float [H, W, C] in [0, 1] (or uint8) → 8-bit PNG."""
    buf = io.BytesIO()
    iio.imwrite(buf, img if img.dtype == np.uint8 else to_uint8(img), extension=".png")
    write_atomic(path, buf.getvalue())


def write_exr(path: Path, depth: np.ndarray) -> None:
    """float depth [H, W] → single-channel float32 OpenEXR ('Z'); needs OpenImageIO."""
    oiio = openimageio(f"{path}: writing EXR")

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".exr")
    os.close(fd)
    try:
        spec = oiio.ImageSpec(depth.shape[1], depth.shape[0], 1, "float")
        spec.channelnames = ("Z",)
        out = oiio.ImageOutput.create(tmp)
        if out is None or not out.open(tmp, spec):
            raise OSError(f"{path}: cannot write EXR ({oiio.geterror()})")
        out.write_image(np.ascontiguousarray(depth, dtype=np.float32))
        out.close()
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def colorize_depth(depth: np.ndarray, acc: np.ndarray, near: float, far: float) -> np.ndarray:
    """Depth [H, W] → RGB [H, W, 3] in [0, 1] (turbo colormap; empty pixels white)."""
    from matplotlib import colormaps

    x = np.clip((depth - near) / max(far - near, 1e-8), 0, 1)
    rgb = colormaps["turbo"](x)[..., :3]
    a = np.clip(acc, 0, 1)[..., None]
    return a * rgb + (1 - a)


def write_video(path: Path, frames: list[np.ndarray], fps: int) -> None:
    """float frames [H, W, 3] → H.264 MP4 through imageio-ffmpeg (its bundled ffmpeg)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".mp4")
    os.close(fd)
    try:
        data = np.stack([to_uint8(f) for f in frames])
        h, w = data.shape[1:3]
        if h % 2 or w % 2:  # yuv420p needs even sizes
            data = np.pad(data, ((0, 0), (0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        iio.imwrite(tmp, data, extension=".mp4", fps=fps, codec="libx264", macro_block_size=1)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
