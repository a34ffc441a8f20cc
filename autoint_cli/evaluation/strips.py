"""The labelled comparison strip of one evaluated view: ground truth | prediction | error.

Layout (white background)::

    ground truth         prediction · PSNR 23.41 dB     |pred - gt| (mean of RGB)
    [gt, enlarged]       [prediction, enlarged]          [heat map, enlarged]  ▮ >= 0.25
                                                                               ▮ 0.125
                                                                               ▮ 0

Views smaller than :data:`MIN_HEIGHT` are enlarged by an integer factor with nearest
neighbours (each pixel a square block, nothing invented), so a 48-px test view can be judged;
the scale bar is the heat map's colormap on its fixed scale (`outputs.ERROR_SCALE`). The
labels are ASCII but for "·": the font bundled with Pillow has no "−" or "≥".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

#: views are enlarged (nearest, integer factor) to at least this height
MIN_HEIGHT = 256
TITLE = 22  # px of title bar above the panels
GAP = 6  # px between panels
BAR = 14  # px width of the colour scale bar
BAR_LABELS = 56  # px for the scale's numbers


@dataclass(frozen=True)
class Layout:
    """Where everything goes, for views of ``height`` × ``width`` pixels: ``scale`` (the
    enlargement), ``panels`` [(top, left)] of gt, prediction and error, ``bar`` (top, left) of
    the scale bar, and the strip's ``size`` (height, width)."""

    scale: int
    panels: tuple[tuple[int, int], ...]
    bar: tuple[int, int]
    size: tuple[int, int]


def layout(height: int, width: int) -> Layout:
    """Example: ``layout(48, 64).scale == 6`` (288 px high panels)."""
    scale = max(1, math.ceil(MIN_HEIGHT / height))
    h, w = height * scale, width * scale
    panels = tuple((TITLE, i * (w + GAP)) for i in range(3))
    bar = (TITLE, 3 * w + 2 * GAP + GAP)
    return Layout(scale, panels, bar, (TITLE + h + 2 * GAP, bar[1] + BAR + BAR_LABELS))


@lru_cache(maxsize=1)
def _font():
    from PIL import ImageFont

    return ImageFont.load_default(size=13)


def labelled_strip(
    gt: np.ndarray,
    pred: np.ndarray,
    heat: np.ndarray,
    psnr: float,
    error_scale: float,
    colours: np.ndarray,
) -> np.ndarray:
    """gt, pred, heat: [H, W, 3] uint8 → the labelled strip [H', W', 3] uint8 (see the module
    docstring); ``psnr`` is the view's; the heat map's scale: ``colours`` [256, 3] uint8 for
    errors 0 … ``error_scale``.

    Example::

        strip = labelled_strip(gt8, pred8, heat, 23.4, ERROR_SCALE, colormap_table())
    """
    from PIL import Image, ImageDraw

    lay = layout(*gt.shape[:2])
    out = np.full((*lay.size, 3), 255, np.uint8)
    for (top, left), img in zip(lay.panels, (gt, pred, heat), strict=True):
        big = img.repeat(lay.scale, 0).repeat(lay.scale, 1)
        out[top : top + big.shape[0], left : left + big.shape[1]] = big
    h = gt.shape[0] * lay.scale
    top, left = lay.bar
    colours = colours[::-1]  # top of the bar: the largest error
    rows = np.linspace(0, len(colours) - 1, h).round().astype(int)
    out[top : top + h, left : left + BAR] = colours[rows][:, None, :]
    canvas = Image.fromarray(out)
    draw = ImageDraw.Draw(canvas)
    font, ink = _font(), (0, 0, 0)
    titles = ("ground truth", f"prediction · PSNR {psnr:.2f} dB", "|pred - gt| (mean of RGB)")
    for (_, x), text in zip(lay.panels, titles, strict=True):
        draw.text((x + 2, 3), text, fill=ink, font=font)
    for frac, text in ((0.0, f">= {error_scale:g}"), (0.5, f"{error_scale / 2:g}"), (1.0, "0")):
        y = top + frac * (h - 1)
        draw.text((left + BAR + 4, y), text, fill=ink, font=font, anchor="lm")
    return np.asarray(canvas)
