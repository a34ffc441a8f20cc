"""Evaluate trained runs: PSNR/SSIM/LPIPS per view and scene, and speed against error.

Renders come from `views.render_split` (or are reused from an earlier render of the same
checkpoint); metrics from `autoint_cli.metrics`; tables and plots from `autoint_cli.evaluation`.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import torch

from ..config import load_config
from ..engine.blocks import Linear as JetLinear
from ..evaluation import EvalProtocol, SpeedPoint, ViewMetrics
from ..metrics import LpipsUnavailable, build_lpips, lpips_protocol, psnr, ssim
from .config import RunConfig
from .run import CONFIG_NAME, load_run, scene_source
from .views import RenderResult, build_model, render_split

DATASET_NAMES = {"blender": "Blender", "llff": "LLFF", "deepvoxels": "DeepVoxels"}


@dataclass
class LoadedRun:
    folder: Path
    cfg: RunConfig
    step: int
    model: torch.nn.Module
    source: object  # SceneRaySource
    variant: str = ""  # told apart from other runs of the same method, N and scene (the folder)

    @property
    def method(self) -> str:
        name = "NeRF" if self.cfg.model == "nerf" else "AutoInt"
        return f"{name} [{self.variant}]" if self.variant else name

    @property
    def scene_name(self) -> str:
        return run_key(self.cfg)[2]


def open_run(folder: str | Path, device: torch.device, variant: str = "") -> LoadedRun:
    cfg, state = load_run(str(folder))
    model = build_model(cfg, state, device)
    return LoadedRun(Path(folder), cfg, state["step"], model, scene_source(cfg), variant)


def run_key(cfg: RunConfig) -> tuple[str, int | None, str]:
    """(model, N or None, scene): runs sharing a key would share a table row."""
    path = cfg.data.path
    scene = "builtin" if path.startswith("builtin") else Path(path).name
    return cfg.model, cfg.field.n_sections if cfg.model == "autoint" else None, scene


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


@contextlib.contextmanager
def without_sampler(model: torch.nn.Module):
    """Render with uniform posts even at the trained N (the "sampler off" points)."""
    sampler = getattr(model, "sampler", None)
    model.sampler = None
    try:
        yield
    finally:
        model.sampler = sampler


def linear_flops(module: torch.nn.Module) -> int:
    """2 × multiply-adds of every Linear layer in ``module`` for one input point."""
    return sum(
        2 * m.in_features * m.out_features
        for m in module.modules()
        if isinstance(m, torch.nn.Linear | JetLinear)
    )


def flops_per_ray(run: LoadedRun, n_sections: int, sampler: bool) -> float:
    """Matmul FLOPs per ray of the evaluation render (activations and compositing excluded)."""
    model = run.model
    if run.cfg.model == "nerf":
        nets = [m for m in model.children() if linear_flops(m)]
        per_eval = sum(linear_flops(m) for m in nets) / max(len(nets), 1)
        return per_eval * float(render_evals(run, n_sections, sampler))
    total = (n_sections + 1) * sum(linear_flops(net) for net in model.nets)
    return float(total + (linear_flops(model.sampler) if sampler else 0))


def render_evals(run: LoadedRun, n_sections: int, sampler: bool) -> int:
    with torch.no_grad(), contextlib.nullcontext() if sampler else without_sampler(run.model):
        rays, _ = run.source.view("test" if run.source.num_views("test") else "val", 0)
        out = run.model.render(rays[:2].to(next(run.model.parameters()).device), None, n_sections)
    return int(out["evals_per_ray"])


def render_or_reuse(
    run: LoadedRun,
    split: str,
    every: int,
    n_sections: int,
    sampler: bool,
    device: torch.device,
    reuse: bool = True,
) -> RenderResult:
    """Render ``split`` at ``n_sections`` (sampler on/off), or reuse an earlier render of the
    same checkpoint and view selection from ``RUN/renders/`` (8-bit PNGs)."""
    trained = n_sections == run.cfg.field.n_sections
    # The folders `autoint render` writes: RUN/renders/<split> for the trained N (sampler as
    # trained), <split>-N<k> for another N; and <split>-N<k>-uniform for the sampler turned off.
    tag = split if trained and sampler else f"{split}-N{n_sections}"
    serves = getattr(run.model, "uses_sampler", lambda n: False)(n_sections)
    tag += "-uniform" if serves and not sampler else ""
    folder = run.folder / "renders" / tag
    stats_file = folder / "stats.json"
    if reuse and stats_file.is_file():
        stats = json.loads(stats_file.read_text())
        views = list(range(0, run.source.num_views(split), every))
        if (stats.get("step"), stats.get("every"), stats.get("views")) == (
            run.step,
            every,
            len(views),
        ):
            return RenderResult(
                folder,
                rgb=[
                    iio.imread(folder / f"rgb_{i:03d}.png").astype(np.float32) / 255 for i in views
                ],
                gt=[run.source.view(split, i)[1].numpy() for i in views],
                views=views,
                stats=stats,
            )
    ctx = contextlib.nullcontext() if sampler else without_sampler(run.model)
    with ctx:
        res = render_split(
            run.model,
            run.cfg,
            run.source,
            split,
            folder,
            device,
            every,
            None if trained else n_sections,
            step=run.step,
        )
    res.stats["sampler"] = sampler and getattr(run.model, "sampler", None) is not None
    return res


def view_metrics(
    run: LoadedRun, res: RenderResult, n_sections: int | None, lpips_model
) -> list[ViewMetrics]:
    """PSNR, SSIM and (when available) LPIPS of every rendered view against its ground truth."""
    out = []
    for view, pred, gt in zip(res.views, res.rgb, res.gt, strict=True):
        lp = None if lpips_model is None else float(lpips_model(pred, gt))
        out.append(
            ViewMetrics(
                run.scene_name,
                run.method,
                n_sections,
                str(view),
                psnr(np.clip(pred, 0, 1), gt),
                ssim(np.clip(pred, 0, 1), gt),
                lp,
            )
        )
    return out


def make_lpips(net: str, device: torch.device):
    """(model or None, protocol string) — None with the 'LPIPS unavailable: …' reason."""
    if net == "none":
        return None, "LPIPS not computed (--lpips none)"
    try:
        return build_lpips(net, str(device)), lpips_protocol(net)
    except LpipsUnavailable as e:
        return None, str(e)


def protocol_for(run: LoadedRun, split: str, views: int, lpips_text: str) -> EvalProtocol:
    scene = run.source.scene
    return EvalProtocol(
        DATASET_NAMES.get(scene.format, scene.format),
        split,
        views,
        f"{scene.width}×{scene.height}",
        scene.background,
        lpips_text,
    )


def speed_point(
    run: LoadedRun, res: RenderResult, n_sections: int, sampler: bool, mean_psnr: float
) -> SpeedPoint:
    nerf = run.cfg.model == "nerf"
    trained = "" if nerf else f" (trained N={run.cfg.field.n_sections})"
    return SpeedPoint(
        run.method + trained,  # one run re-rendered at several N: say which model it is
        None if nerf else n_sections,
        None if nerf else sampler,
        mean_psnr,
        res.stats["ms_per_frame_mean"],
        res.stats["evals_per_ray"],
        # Nominal FLOPs scaled to the evaluations made (box misses and early termination skip
        # network calls); exact up to the sampler's small share being scaled alike.
        flops_per_ray(run, n_sections, sampler)
        * res.stats.get("evals_per_ray_actual", res.stats["evals_per_ray"])
        / max(res.stats["evals_per_ray"], 1),
    )
