"""Render whole views of a trained run (integral mode) and write them out, with timings."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..data.images import colorize_depth
from ..device import synchronize
from ..errors import UserError
from ..fileio import has_openimageio, write_exr, write_json, write_png, write_video
from ..stamps import stamps
from .config import RunConfig
from .sources import SceneRaySource
from .trainer import build_field, render_rays

SPLITS = ("test", "val", "train", "path")


@dataclass
class RenderResult:
    """What `render_split` produced: per-view images (kept for evaluation) and statistics."""

    folder: Path
    rgb: list[np.ndarray] = field(default_factory=list)  # [H, W, 3] each, clipped to [0, 1]
    gt: list[np.ndarray | None] = field(default_factory=list)  # ground truth (None on path)
    views: list[int] = field(default_factory=list)  # indices within the split
    stats: dict = field(default_factory=dict)


def build_model(cfg: RunConfig, state: dict, device: torch.device) -> torch.nn.Module:
    model = build_field(cfg).to(device)
    model.load_state_dict(state["model"])
    return model.eval()


def render_split(
    model: torch.nn.Module,
    cfg: RunConfig,
    source: SceneRaySource,
    split: str,
    out_dir: Path,
    device: torch.device,
    every: int = 1,
    n_sections: int | None = None,
    limit: int | None = None,
    write: bool = True,
    step: int | None = None,
) -> RenderResult:
    """Render every ``every``-th view of ``split`` ('path': the scene's render path) and write
    ``rgb_XXX.png``, ``depth_XXX.exr`` (where OpenImageIO is installed: ``stats["depth_exr"]``),
    ``depth_XXX.png`` (+ ``video.mp4`` for the path) and ``stats.json``. ms/frame is the render
    alone (rays already on ``device``; AutoInt and NeRF alike), per frame after one warm-up
    frame, device synchronised.
    """
    scene = source.scene
    if split == "path":
        if scene.render_poses is None or not len(scene.render_poses):
            raise UserError(f"{scene.source}: this scene has no render path")
        poses = list(scene.render_poses)
        items = [(i, source.pose_rays(p), None) for i, p in enumerate(poses)][::every]
    else:
        if split not in scene.splits:
            raise UserError(
                f"split {split!r}: not in {scene.source} (has {', '.join(scene.splits)})"
            )
        idx = range(0, source.num_views(split), every)
        items = [(i, *source.view(split, i)) for i in idx]
    if limit:
        items = items[:limit]
    if not items:
        raise UserError(f"split {split!r} of {scene.source} has no views to render")
    bg = None if source.background is None else source.background.to(device)
    dtype = torch.float64 if cfg.render.precision == "fp64" else None
    k = scene.intrinsics[0]
    result = RenderResult(Path(out_dir))
    exr = has_openimageio()

    def render(rays):
        rc = cfg.render
        return render_rays(
            model, rays, bg, rc.chunk, dtype, n_sections, rc.early_stop, rc.stop_group
        )

    render(items[0][1][: min(len(items[0][1]), cfg.render.chunk)].to(device))  # warm-up
    times, negatives, frames, evals, actual = [], 0, [], 0, []
    for i, rays, image in items:
        rays = rays.to(device)  # the host→device copy is not part of ms/frame
        synchronize(device)
        t0 = time.perf_counter()
        out = render(rays)
        synchronize(device)
        times.append(time.perf_counter() - t0)
        negatives += out["negative_sections"]
        evals = out["evals_per_ray"]
        actual.append(out["evals_per_ray_actual"])
        rgb = out["rgb"].clamp(0, 1).view(k.height, k.width, 3).cpu().numpy()
        depth = out["depth"].view(k.height, k.width).cpu().numpy()
        acc = out["acc"].view(k.height, k.width).cpu().numpy()
        result.rgb.append(rgb)
        result.gt.append(None if image is None else image.numpy())
        result.views.append(i)
        if write:
            near, far = scene.view_near_far(0)
            write_png(result.folder / f"rgb_{i:03d}.png", rgb)
            if exr:
                write_exr(result.folder / f"depth_{i:03d}.exr", depth)
            write_png(result.folder / f"depth_{i:03d}.png", colorize_depth(depth, acc, near, far))
        frames.append(rgb)
    ms = 1e3 * np.array(times)
    autoint = cfg.model == "autoint"
    result.stats = {
        "split": split,
        "views": len(items),
        "every": every,
        "height": k.height,
        "width": k.width,
        "model": cfg.model,
        "n_sections": (n_sections or cfg.field.n_sections) if autoint else None,
        "sampler": getattr(model, "uses_sampler", lambda n: False)(n_sections),
        "evals_per_ray": evals,  # nominal
        "evals_per_ray_actual": float(np.mean(actual)),  # box misses, early termination
        "early_stop": cfg.render.early_stop if autoint else 0.0,
        "negative_sections": int(negatives),
        "ms_per_frame_mean": float(ms.mean()),
        "ms_per_frame_std": float(ms.std()),
        "ms_per_frame": [round(float(t), 3) for t in ms],
        "device": str(device),
        "depth_exr": exr and write,
        "step": step,  # the checkpoint rendered, when known (renders are reused by eval)
        "stamps": stamps(device, cfg.train.seed),
    }
    if write:
        if split == "path":
            write_video(result.folder / "video.mp4", frames, cfg.render.fps)
        write_json(result.folder / "stats.json", result.stats)
    return result
