"""Score rendered views: PSNR/SSIM/LPIPS per view, the protocol, and speed points.

Renders come from `runs.Run.render` (fresh, or reused float colours of an earlier render of
the same checkpoint); metrics from `autoint_cli.evaluation.metrics`; tables and plots from
`autoint_cli.evaluation`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..config import load_config
from ..render.registry import model_spec
from ..training.config import RunConfig
from ..training.run import CONFIG_NAME
from .metrics import LpipsUnavailable, build_lpips, lpips_protocol, psnr, ssim
from .records import ViewMetrics
from .speed import SpeedPoint
from .tables import EvalProtocol
from .views import RenderResult

DATASET_NAMES = {"blender": "Blender", "llff": "LLFF", "deepvoxels": "DeepVoxels"}


def run_key(cfg: RunConfig) -> tuple[str, int | None, str]:
    """(model, N or None, scene): runs sharing a key would share a table row."""
    path = cfg.data.path
    scene = "builtin" if path.startswith("builtin") else Path(path).name
    return cfg.model, model_spec(cfg.model).n_sections(cfg), scene


def variants(folders: list[str]) -> list[str]:
    """A name per run folder: "" when its (model, N, scene) is unique among ``folders``, else
    the folder's name, so that e.g. two AutoInt N=32 runs on lego get a row each instead of
    being averaged into one. Folders that are not runs get "" (`open_run` says what is wrong)."""
    keys = []
    for folder in folders:
        config = Path(folder) / CONFIG_NAME
        keys.append(run_key(load_config(RunConfig, config)) if config.is_file() else None)
    return [
        Path(f).resolve().name if k is not None and keys.count(k) > 1 else ""
        for f, k in zip(folders, keys, strict=True)
    ]


def score_view(
    scene: str, method: str, n_sections: int | None, name: str, pred, gt, lpips_model
) -> ViewMetrics:
    """PSNR, SSIM and (when ``lpips_model``) LPIPS of one view: pred, gt [H, W, 3] float32."""
    lp = None if lpips_model is None else lpips_model(pred, gt)  # None: images too small
    pred = np.clip(pred, 0, 1)
    return ViewMetrics(scene, method, n_sections, name, psnr(pred, gt), ssim(pred, gt), lp)


def view_metrics(
    scene: str, method: str, res: RenderResult, n_sections: int | None, lpips_model
) -> list[ViewMetrics]:
    """`score_view` of every view of a render with its float colours, named by image."""
    names = res.names or [str(v) for v in res.views]
    return [
        score_view(scene, method, n_sections, name, pred, gt, lpips_model)
        for name, pred, gt in zip(names, res.rgb, res.gt, strict=True)
    ]


def make_lpips(net: str, device: torch.device):
    """(model or None, protocol string) — None with the 'LPIPS unavailable: …' reason."""
    if net == "none":
        return None, "LPIPS not computed (--lpips none)"
    try:
        return build_lpips(net, str(device)), lpips_protocol(net)
    except LpipsUnavailable as e:
        return None, str(e)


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
