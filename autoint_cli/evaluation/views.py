"""Render whole views of a trained model (evaluation render) and write them out, with timings.

A render folder holds per view ``rgb_XXX.png`` (8-bit, to look at), ``rgb_XXX.npy`` (the float
colours, what metrics read back), ``depth_XXX.png`` (+ ``depth_XXX.exr`` with OpenImageIO),
``video.mp4`` for the render path, and ``stats.json``. Folders are named by `runs.Run`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..data.images import colorize_depth
from ..device import synchronize
from ..errors import UserError
from ..fileio import has_openimageio, write_exr, write_json, write_npy, write_png, write_video
from ..rays import SceneRaySource
from ..render.model import AS_TRAINED, RenderOptions, render_rays
from ..stamps import stamps
from ..training import distributed
from ..training.config import RunConfig

SPLITS = ("test", "val", "train", "path")


@dataclass
class RenderResult:
    """What `render_split` produced: per-view images (kept for evaluation) and statistics."""

    folder: Path
    rgb: list[np.ndarray] = field(default_factory=list)  # [H, W, 3] float32, clipped to [0, 1]
    gt: list[np.ndarray | None] = field(default_factory=list)  # ground truth (None on path)
    views: list[int] = field(default_factory=list)  # indices within the split
    stats: dict = field(default_factory=dict)


def split_views(source: SceneRaySource, split: str, every: int = 1, limit: int | None = None):
    """[(index, rays, image [H, W, 3] or None)] of every ``every``-th view of ``split`` ('path':
    the scene's render path), at most ``limit``."""
    scene = source.scene
    if split == "path":
        if scene.render_poses is None or not len(scene.render_poses):
            raise UserError(f"{scene.source}: this scene has no render path")
        items = [(i, source.pose_rays(p), None) for i, p in enumerate(scene.render_poses)]
        items = items[::every]
    else:
        if split not in scene.splits:
            raise UserError(
                f"split {split!r}: not in {scene.source} (has {', '.join(scene.splits)})"
            )
        items = [(i, *source.view(split, i)) for i in range(0, source.num_views(split), every)]
    items = items[:limit] if limit else items
    if not items:
        raise UserError(f"split {split!r} of {scene.source} has no views to render")
    return items


def read_rgb(folder: Path, view: int) -> np.ndarray:
    """The float colours [H, W, 3] that `render_split` wrote for ``view``."""
    return np.load(folder / f"rgb_{view:03d}.npy", allow_pickle=False)


def _write_view(folder: Path, i: int, rgb, depth, acc, near_far, exr: bool) -> None:
    write_png(folder / f"rgb_{i:03d}.png", rgb)
    write_npy(folder / f"rgb_{i:03d}.npy", rgb)
    if exr:
        write_exr(folder / f"depth_{i:03d}.exr", depth)
    write_png(folder / f"depth_{i:03d}.png", colorize_depth(depth, acc, *near_far))


def render_split(
    model: torch.nn.Module,
    cfg: RunConfig,
    source: SceneRaySource,
    split: str,
    out_dir: Path,
    device: torch.device,
    every: int = 1,
    options: RenderOptions = AS_TRAINED,
    limit: int | None = None,
    write: bool = True,
    step: int | None = None,
) -> RenderResult:
    """Render every ``every``-th view of ``split`` with ``options`` and (``write``) write the
    folder described in the module docstring (``stats["depth_exr"]``: EXRs written). ms/frame
    is the render alone (rays already on ``device``), per frame after one warm-up chunk,
    device synchronised. ``step``: the checkpoint rendered (stats; renders are reused by eval).
    Under torchrun each rank renders (and writes) its share of the views and rank 0 gathers
    them: its result holds every view, the video and ``stats.json``; the other ranks return
    their own views only.
    """
    scene = source.scene
    items = split_views(source, split, every, limit)
    bg = None if source.background is None else source.background.to(device)
    k = scene.intrinsics[0]
    result = RenderResult(Path(out_dir))
    exr = has_openimageio() and write
    chunk = cfg.render.chunk
    everything, items = items, distributed.shard(items)
    if items:  # warm-up
        first = items[0][1][: min(len(items[0][1]), chunk)].to(device)
        render_rays(model, first, bg, chunk, options)
    times, negatives, actual, out = [], 0, [], None
    for i, rays, image in items:
        rays = rays.to(device)  # the host→device copy is not part of ms/frame
        synchronize(device)
        t0 = time.perf_counter()
        out = render_rays(model, rays, bg, chunk, options)
        synchronize(device)
        times.append(time.perf_counter() - t0)
        negatives += int(out.negative_sections)
        actual.append(float(out.evals_per_ray_actual))
        rgb = out.rgb.clamp(0, 1).view(k.height, k.width, 3).cpu().numpy()
        result.rgb.append(rgb)
        result.gt.append(None if image is None else image.numpy())
        result.views.append(i)
        if write:
            depth = out.depth.view(k.height, k.width).cpu().numpy()
            acc = out.acc.view(k.height, k.width).cpu().numpy()
            _write_view(result.folder, i, rgb, depth, acc, scene.view_near_far(0), exr)
    meta = None if out is None else (out.n_sections, out.sampler, out.evals_per_ray)
    if distributed.active():
        mine = (result.views, result.rgb, result.gt, times, negatives, actual, meta)
        parts = distributed.gather(mine)
        if parts is None:
            return result
        result.views, result.rgb, result.gt, times, actual = [], [], [], [], []
        for views, rgbs, gts, ts, _, act, m in parts:  # rank order = view order
            result.views += views
            result.rgb += rgbs
            result.gt += gts
            times += ts
            actual += act
            meta = meta or m  # None from a rank without views
        negatives = sum(part[4] for part in parts)
        items = everything
    n_sections, sampler, evals = meta
    ms = 1e3 * np.array(times)
    result.stats = {
        "split": split,
        "views": len(items),
        "every": every,
        "height": k.height,
        "width": k.width,
        "model": cfg.model,
        "n_sections": n_sections,
        "sampler": sampler,
        "evals_per_ray": evals,  # nominal
        "evals_per_ray_actual": float(np.mean(actual)),  # box misses, early termination
        "early_stop": options.early_stop,
        "negative_sections": negatives,
        "ms_per_frame_mean": float(ms.mean()),
        "ms_per_frame_std": float(ms.std()),
        "ms_per_frame": [round(float(t), 3) for t in ms],
        "device": str(device),
        "depth_exr": exr,
        "step": step,
        "stamps": stamps(device, cfg.train.seed),
    }
    if write:
        if split == "path":
            write_video(result.folder / "video.mp4", result.rgb, cfg.render.fps)
        write_json(result.folder / "stats.json", result.stats)
    return result
