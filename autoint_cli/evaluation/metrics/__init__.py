"""Image-quality metrics with the field's protocol: PSNR, SSIM (as tf.image.ssim), LPIPS v0.1.

Example::

    from autoint_cli.evaluation.metrics import psnr, ssim, lpips_distance, LpipsUnavailable
    psnr(pred, gt), ssim(pred, gt)          # pred, gt: [H, W, 3] in [0, 1]
    lpips_distance(pred, gt, net="alex")    # or raises LpipsUnavailable
"""

from .lpips_metric import (
    LpipsModel,
    LpipsUnavailable,
    build_lpips,
    lpips_distance,
    lpips_protocol,
)
from .quality import PSNR_PROTOCOL, SSIM_PROTOCOL, as_unit_image, psnr, psnr_from_mse, ssim

__all__ = [
    "PSNR_PROTOCOL",
    "SSIM_PROTOCOL",
    "LpipsModel",
    "LpipsUnavailable",
    "as_unit_image",
    "build_lpips",
    "lpips_distance",
    "lpips_protocol",
    "psnr",
    "psnr_from_mse",
    "ssim",
]
