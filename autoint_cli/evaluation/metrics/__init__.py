"""Image-quality metrics with the field's protocol: PSNR, SSIM (as tf.image.ssim), LPIPS v0.1.

Example::

    from autoint_cli.evaluation.metrics import psnr, ssim, lpips_distance, LpipsUnavailable
    psnr(pred, gt), ssim(pred, gt)          # pred, gt: [H, W, 3] in [0, 1]
    lpips_distance(pred, gt, net="alex")    # None under MIN_SIZE px; or raises LpipsUnavailable
"""

from .lpips_metric import (
    MIN_SIZE,
    LpipsModel,
    LpipsNet,
    LpipsUnavailable,
    build_lpips,
    lpips_distance,
    lpips_protocol,
    skip_note,
)
from .quality import PSNR_PROTOCOL, SSIM_PROTOCOL, as_unit_image, psnr, psnr_from_mse, ssim

__all__ = [
    "MIN_SIZE",
    "PSNR_PROTOCOL",
    "SSIM_PROTOCOL",
    "LpipsModel",
    "LpipsNet",
    "LpipsUnavailable",
    "as_unit_image",
    "build_lpips",
    "lpips_distance",
    "lpips_protocol",
    "psnr",
    "psnr_from_mse",
    "skip_note",
    "ssim",
]
