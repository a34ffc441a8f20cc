"""PSNR and SSIM on [0, 1] images, with the field's protocol (NeRF / tf.image.ssim).

Example::

    psnr(pred, gt)   # 10·log10(1 / MSE); identical images give math.inf
    ssim(pred, gt)   # as tf.image.ssim(pred, gt, max_val=1.0), averaged over channels
"""

from __future__ import annotations

import math

import numpy as np
from skimage.metrics import structural_similarity

PSNR_PROTOCOL = "PSNR = 10·log10(1/MSE) on [0, 1] images, per view, mean over views (identical: ∞)"
SSIM_PROTOCOL = (
    "SSIM as tf.image.ssim: 11×11 Gaussian window, σ=1.5, K1=0.01, K2=0.03, per channel, "
    "averaged (scikit-image structural_similarity, gaussian_weights=True, "
    "use_sample_covariance=False, data_range=1)"
)

# Values a float render may overshoot [0, 1] by through rounding before it counts as an error.
_RANGE_SLACK = 1e-6


def as_unit_image(img, name: str = "image") -> np.ndarray:
    """``img`` as float64 in [0, 1]: uint8 is divided by 255, floats must already be in range.

    img: array-like  # [H, W, C] or [H, W]; uint8 or float in [0, 1]
    """
    a = np.asarray(img)
    if a.dtype == np.uint8:
        return a.astype(np.float64) / 255.0
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{name}: dtype {a.dtype} is not numeric")
    a = a.astype(np.float64)
    if a.size and (
        not np.all(np.isfinite(a)) or a.min() < -_RANGE_SLACK or a.max() > 1 + _RANGE_SLACK
    ):
        raise ValueError(
            f"{name}: values in [{np.nanmin(a):.4g}, {np.nanmax(a):.4g}] are not a [0, 1] image "
            "(clip renders to [0, 1] first)"
        )
    return np.clip(a, 0.0, 1.0)


def _pair(pred, gt) -> tuple[np.ndarray, np.ndarray]:
    p, g = as_unit_image(pred, "pred"), as_unit_image(gt, "gt")
    if p.shape != g.shape:
        raise ValueError(f"pred {p.shape} and gt {g.shape} differ in shape")
    if p.ndim not in (2, 3) or min(p.shape[:2]) == 0:
        raise ValueError(f"images of shape {p.shape}: want [H, W] or [H, W, C]")
    return p, g


def psnr(pred, gt, data_range: float | None = None) -> float:
    """Peak signal-to-noise ratio in dB; ``math.inf`` when identical.

    pred, gt: np.ndarray  # [H, W, 3] (or [H, W]) in [0, 1], same shape
    data_range: None for images on [0, 1] (checked, the protocol above); else any arrays of
        one shape with this peak-to-peak range (e.g. a sinogram's), unchecked

    Example: ``psnr(np.full((2, 2), 0.5), np.full((2, 2), 0.6))`` is 20.0 dB (MSE 0.01), up to
    rounding.
    """
    if data_range is not None:
        mse = float(np.mean((np.asarray(pred) - np.asarray(gt)) ** 2))
        return psnr_from_mse(mse, data_range)
    p, g = _pair(pred, gt)
    return psnr_from_mse(float(np.mean((p - g) ** 2)))


def psnr_from_mse(mse: float, data_range: float = 1.0) -> float:
    """10·log10(data_range² / mse) in dB; ``math.inf`` for a zero error."""
    return math.inf if mse == 0.0 else 10.0 * math.log10(data_range**2 / mse)


def ssim(pred, gt) -> float:
    """Structural similarity exactly as ``tf.image.ssim(pred, gt, max_val=1.0)``.

    11×11 Gaussian window (σ=1.5), K1=0.01, K2=0.03, population covariances, statistics over the
    valid (un-padded) window positions only, mean over pixels then channels.

    pred, gt: np.ndarray  # [H, W, 3] (or [H, W]) in [0, 1], H and W at least 11
    """
    p, g = _pair(pred, gt)
    if min(p.shape[:2]) < 11:
        raise ValueError(f"images of shape {p.shape}: SSIM's 11×11 window needs H, W >= 11")
    return float(
        structural_similarity(
            p,
            g,
            gaussian_weights=True,
            sigma=1.5,
            use_sample_covariance=False,
            data_range=1.0,
            K1=0.01,
            K2=0.03,
            channel_axis=-1 if p.ndim == 3 else None,
        )
    )
