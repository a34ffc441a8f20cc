"""Image files in and out: reading (imageio), integer-factor area downscaling (numpy block means),
background compositing, and writing PNGs for the built-in scene.

Every problem with a file becomes a one-line :class:`~autoint_cli.errors.UserError` that names
the file, so loaders never leak a decoder traceback to the user.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from ..errors import UserError
from .cache import cached_arrays

#: Extensions accepted as images when a loader lists a folder (case-insensitive), as NeRF's LLFF
#: loader does (JPG/jpg/png) plus the obvious variants.
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg")

# Background names accepted by the loaders: RGB value composited under the alpha, or None = keep
# the alpha channel.
BACKGROUNDS = {"white": 1.0, "black": 0.0, "none": None}


def list_images(folder: Path) -> list[Path]:
    """Image files of ``folder`` sorted by name (the LLFF/NeRF order)."""
    return sorted(
        p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS
    )


def read_image(path: Path) -> np.ndarray:
    """Read one image as float32 in [0, 1], shape [H, W, C] with C in {1, 3, 4}.

    8- and 16-bit integer files are divided by their maximum code value. A missing, unreadable or
    truncated file raises ``UserError`` naming it.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: image file not found")
    try:
        # pillow for the formats datasets use: no probing of every imageio plugin on bad files
        plugin = "pillow" if path.suffix.lower() in IMAGE_EXTENSIONS else None
        img = iio.imread(path, plugin=plugin)
    except Exception as e:  # the decoders raise many types (OSError, SyntaxError, ValueError ...)
        reason = str(e).splitlines()[0] if str(e) else type(e).__name__
        if "can not handle" in reason or "cannot identify" in reason:
            reason = "not a decodable PNG/JPEG file"
        raise UserError(f"{path}: cannot read image ({reason})") from None
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3 or img.shape[-1] not in (1, 3, 4) or img.shape[0] == 0 or img.shape[1] == 0:
        raise UserError(f"{path}: unsupported image shape {tuple(img.shape)}")
    if np.issubdtype(img.dtype, np.integer):
        return img.astype(np.float32) / np.float32(np.iinfo(img.dtype).max)
    return np.clip(img.astype(np.float32), 0.0, 1.0)


def check_factor(path: Path, hw: tuple[int, int], factor: int) -> tuple[int, int]:
    """Size after downscaling [H, W] by ``factor``; ``UserError`` if it does not divide both."""
    if not isinstance(factor, int) or isinstance(factor, bool) or factor < 1:
        raise UserError(f"{path}: downscale factor must be a positive integer, got {factor!r}")
    h, w = hw
    if factor > min(h, w):
        raise UserError(
            f"{path}: downscale factor {factor} is larger than the image size {w}x{h} "
            "(W x H): lower data.factor"
        )
    if h % factor or w % factor:
        fits = [f for f in range(2, min(h, w) + 1) if h % f == w % f == 0][:8]
        which = f"; factors that do: {', '.join(map(str, fits))}" if fits else "; only 1 does"
        raise UserError(
            f"{path}: downscale factor {factor} does not divide the image size {w}x{h} (W x H)"
            f"{which} (data.factor)"
        )
    return h // factor, w // factor


def downscale(img: np.ndarray, factor: int) -> np.ndarray:
    """Area (box-filter) downscale of [H, W, C] float32 by an integer factor that divides H and W.

    Each output pixel [H/factor, W/factor, C] is the mean of a ``factor``×``factor`` block, so no
    aliasing and no blur beyond the block. Callers check the factor first with
    :func:`check_factor` (a factor that does not divide the size is refused, not cropped).
    """
    if factor == 1:
        return img
    h, w, c = img.shape
    if h % factor or w % factor:
        raise ValueError(f"downscale factor {factor} does not divide {w}x{h} (use check_factor)")
    blocks = np.asarray(img, np.float32).reshape(h // factor, factor, w // factor, factor, c)
    # Summed one block pixel at a time in row-major order, in float32, then divided: the order
    # OpenImageIO's box resize uses, so the result is bit-identical to it at power-of-two factors
    # (what earlier versions computed with OpenImageIO); numpy's own sum may reorder (pairwise).
    acc = np.zeros((h // factor, w // factor, c), np.float32)
    for dy in range(factor):
        for dx in range(factor):
            acc += blocks[:, dy, :, dx]
    acc /= np.float32(factor * factor)
    return acc


def composite(img: np.ndarray, background: float | None) -> np.ndarray:
    """Composite straight-alpha RGBA [H, W, 4] over a constant ``background`` (NeRF:
    ``rgb * a + bg * (1 - a)``); RGB images pass through; ``None`` keeps RGBA."""
    if img.shape[-1] == 1:
        img = np.repeat(img, 3, axis=-1)
    if img.shape[-1] == 3:
        if background is None:
            return np.concatenate([img, np.ones_like(img[..., :1])], axis=-1)
        return img
    if background is None:
        return img
    rgb, a = img[..., :3], img[..., 3:]
    return rgb * a + np.float32(background) * (1.0 - a)


def prepare(img: np.ndarray, factor: int, background: float | None) -> np.ndarray:
    """Composite then downscale: compositing is linear, so this equals compositing the
    area-averaged *premultiplied* image, which is what a renderer integrating over the pixel
    sees (resizing straight-alpha RGBA first, as NeRF's half_res path does, darkens/brightens
    edges). With ``background=None`` the colour is averaged premultiplied and un-premultiplied
    again, so RGBA output keeps straight alpha."""
    if background is not None or img.shape[-1] != 4:
        return downscale(composite(img, background), factor)
    if factor == 1:
        return img
    a = img[..., 3:]
    small = downscale(np.concatenate([img[..., :3] * a, a], axis=-1), factor)
    rgb, a = small[..., :3], small[..., 3:]
    rgb = np.where(a > 0, rgb / np.maximum(a, 1e-12), 0.0)
    return np.concatenate([np.clip(rgb, 0.0, 1.0), a], axis=-1).astype(np.float32)


def load_stack(
    paths: Sequence[Path],
    factor: int,
    background: float | None,
    source: Path | None = None,
    fix: Callable[[np.ndarray], np.ndarray] | None = None,
    alpha: list | None = None,
    cache_tag: str | None = None,
) -> np.ndarray:
    """Read, composite and downscale ``paths`` into one preallocated float32 array
    [n, H/factor, W/factor, C] (C = 3, or 4 when ``background`` is None), decoding in a few
    threads (the decoders release the GIL). With ``alpha`` (an empty list), it receives the
    area-downscaled alpha [n, H/factor, W/factor] float32 as its one item (ones for RGB files).

    ``cache_tag`` (the loader's name, standing for what ``fix`` does): keep the result in the
    scene cache (:mod:`autoint_cli.data.cache`) and reuse it while the files are unchanged.
    """
    if cache_tag is None:
        return _decode_stack(paths, factor, background, source, fix, alpha)
    names = ("images", "alpha") if alpha is not None else ("images",)

    def build() -> dict[str, np.ndarray]:
        masks: list | None = [] if alpha is not None else None
        images = _decode_stack(paths, factor, background, source, fix, masks)
        return dict(zip(names, [images, *(masks or [])]))

    def shapes() -> dict[str, tuple]:  # what the files give, from the first one's header
        h, w = check_factor(paths[0], iio.improps(paths[0]).shape[:2], factor)
        return {"images": (len(paths), h, w, 3 if background is not None else 4),
                "alpha": (len(paths), h, w)}  # fmt: skip

    arrays = cached_arrays(
        paths, names, build, shapes, tag=cache_tag, factor=factor, background=background
    )
    if alpha is not None:
        alpha.append(arrays["alpha"])
    return arrays["images"]


def _decode_stack(paths, factor, background, source, fix, alpha) -> np.ndarray:
    """`load_stack` without the cache.

    The array is allocated once from the first image's size, so peak memory is the result plus
    a few full-resolution images in flight. Images whose size differs from the first raise
    ``UserError`` naming both files.
    """
    if not paths:
        raise UserError(f"{source}: no images found")
    first = read_image(paths[0])
    hw = first.shape[:2]
    h, w = check_factor(paths[0], hw, factor)
    out = np.empty((len(paths), h, w, 3 if background is not None else 4), np.float32)
    mask = np.ones((len(paths), h, w), np.float32) if alpha is not None else None

    def one(i: int, img: np.ndarray | None = None) -> None:
        img = read_image(paths[i]) if img is None else img
        if img.shape[:2] != hw:
            raise UserError(
                f"{paths[i]}: image size {img.shape[1]}x{img.shape[0]} differs from "
                f"{hw[1]}x{hw[0]} of {paths[0].name} (all views must have one size)"
            )
        if fix is not None:
            img = fix(img)
        out[i] = prepare(img, factor, background)
        if mask is not None and img.shape[-1] == 4:
            mask[i] = downscale(np.ascontiguousarray(img[..., 3:]), factor)[..., 0]

    one(0, first)
    workers = max(1, min(4, os.cpu_count() or 1))
    with ThreadPoolExecutor(workers) as pool:
        for f in [pool.submit(one, i) for i in range(1, len(paths))]:
            f.result()  # re-raises the first UserError in file order
    if alpha is not None:
        alpha.append(mask)
    return out


def colorize_depth(depth: np.ndarray, acc: np.ndarray, near: float, far: float) -> np.ndarray:
    """Depth [H, W] → RGB [H, W, 3] in [0, 1] (turbo colormap; empty pixels white)."""
    from matplotlib import colormaps

    x = np.clip((depth - near) / max(far - near, 1e-8), 0, 1)
    rgba = np.concatenate([colormaps["turbo"](x)[..., :3], np.clip(acc, 0, 1)[..., None]], -1)
    return composite(rgba, 1.0)
