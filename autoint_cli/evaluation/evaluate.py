"""Score rendered views: every registered metric per view, the protocol, and speed points.

Renders come from `runs.Run.render` (fresh, or reused float colours of an earlier render of
the same checkpoint); metrics from `autoint_cli.metrics`; tables and plots from
`autoint_cli.evaluation`.
"""

from __future__ import annotations

import torch

from ..metrics import LpipsUnavailable, ScoringTools, build_lpips, lpips_protocol, score_images
from .records import ViewMetrics
from .speed import SpeedPoint
from .tables import EvalProtocol
from .views import RenderResult

DATASET_NAMES = {"blender": "Blender", "llff": "LLFF", "deepvoxels": "DeepVoxels"}


def score_view(
    scene: str, method: str, n_sections: int | None, name: str, pred, gt, tools: ScoringTools
) -> ViewMetrics:
    """Every registered metric (`autoint_cli.metrics`) of one view: pred, gt [H, W, 3]
    float32; pred is clipped to [0, 1].

    Example: ``score_view("lego", "AutoInt", 8, "r_0", pred, gt, ScoringTools()).psnr``."""
    return ViewMetrics(scene, method, n_sections, name, **score_images(pred, gt, tools))


def view_metrics(
    scene: str, method: str, res: RenderResult, n_sections: int | None, tools: ScoringTools
) -> list[ViewMetrics]:
    """`score_view` of every view of a render with its float colours, named by image."""
    names = res.names or [str(v) for v in res.views]
    return [
        score_view(scene, method, n_sections, name, pred, gt, tools)
        for name, pred, gt in zip(names, res.rgb, res.gt, strict=True)
    ]


def scoring_tools(net: str, device: torch.device) -> ScoringTools:
    """The LPIPS network ``net`` ("alex", "vgg"; "none": not computed) on ``device``, with its
    protocol sentence, or None with the 'LPIPS unavailable: …' reason."""
    if net == "none":
        return ScoringTools(None, "LPIPS not computed (--lpips none)")
    try:
        return ScoringTools(build_lpips(net, str(device)), lpips_protocol(net))
    except LpipsUnavailable as e:
        return ScoringTools(None, str(e))


def protocol_for(scene, split: str, views: int, lpips_text: str) -> EvalProtocol:
    return EvalProtocol(
        DATASET_NAMES.get(scene.format, scene.format),
        split,
        views,
        f"{scene.width}×{scene.height}",
        scene.background,
        lpips_text,
    )


def speed_point(
    label: str,
    n_sections: int | None,
    sampler: bool | None,
    flops_per_ray: float,
    res: RenderResult,
    mean_psnr: float,
) -> SpeedPoint:
    """One point of the speed plot; ``flops_per_ray`` nominal, scaled here to the evaluations
    made (box misses and early termination skip network calls; exact up to the sampler's
    small share being scaled alike)."""
    s = res.stats
    return SpeedPoint(
        label,
        n_sections,
        sampler,
        mean_psnr,
        s["ms_per_frame_mean"],
        s["evals_per_ray"],
        flops_per_ray
        * s.get("evals_per_ray_actual", s["evals_per_ray"])
        / max(s["evals_per_ray"], 1),
    )
