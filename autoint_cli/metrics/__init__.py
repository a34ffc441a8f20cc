"""Image-quality metrics with the field's protocol: PSNR, SSIM (as tf.image.ssim), LPIPS v0.1.

Example::

    from autoint_cli.metrics import psnr, ssim, lpips_distance, LpipsUnavailable
    psnr(pred, gt), ssim(pred, gt)          # pred, gt: [H, W, 3] in [0, 1]
    lpips_distance(pred, gt, net="alex")    # None under MIN_SIZE px; or raises LpipsUnavailable
    score_images(pred, gt)                  # every registered metric: {"psnr": ..., ...}

Adding a metric: one `register_metric` call (see `registry`).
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
from .registry import (
    Metric,
    ScoringTools,
    get_metric,
    metric_names,
    metrics,
    register_metric,
    score_images,
    std_over_views,
    unregister_metric,
)

__all__ = [
    "MIN_SIZE",
    "PSNR_PROTOCOL",
    "SSIM_PROTOCOL",
    "LpipsModel",
    "LpipsNet",
    "LpipsUnavailable",
    "Metric",
    "ScoringTools",
    "as_unit_image",
    "build_lpips",
    "get_metric",
    "lpips_distance",
    "lpips_protocol",
    "metric_names",
    "metrics",
    "psnr",
    "psnr_from_mse",
    "register_metric",
    "score_images",
    "skip_note",
    "ssim",
    "std_over_views",
    "unregister_metric",
]
