"""Render whole views of a trained model (evaluation render) and write them out, with timings.

A render folder holds per view ``rgb_XXX.png`` (8-bit, to look at), ``depth_XXX.png``
(+ ``depth_XXX.exr`` with OpenImageIO), ``video.mp4`` for the render path, and ``stats.json``;
with ``save_float`` also ``rgb_XXX.npy``, the float colours [H, W, 3] float32 (7.7 MB per
800×800 view), which are what an evaluation may reuse instead of rendering again: its metrics
are then those of a fresh render, bit for bit. ``XXX`` is the view's index within the split;
`view_name` gives its image's name (``r_12``). Folders are named by `runs.Run`.

Views are rendered one at a time: a view's rays are built when it is rendered and dropped
after, and each view's float colours go to ``on_view`` (an evaluation scores them there) and,
with ``save_float``, to the folder, from which a `RenderResult` reads them (and the ground
truth) back one view at a time, so memory does not grow with the number of views.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..data.images import colorize_depth
from ..device import synchronize
from ..errors import UserError
from ..fileio import has_openimageio, write_exr, write_json, write_npy, write_png, write_video
from ..progress import Progress
from ..rays import SceneRaySource
from ..render.model import AS_TRAINED, RenderOptions, render_rays
from ..stamps import stamps
from ..training import distributed
from ..training.config import RunConfig

SPLITS = ("test", "val", "train", "path")


class ViewImages(Sequence):
    """Per-view images [H, W, 3] float32 (or None), each loaded when it is asked for and not
    kept: iterating holds one view at a time, however many views there are."""

    def __init__(self, views: Sequence[int], load: Callable[[int], np.ndarray | None]):
        self.views, self._load = list(views), load

    def __len__(self) -> int:
        return len(self.views)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self._load(v) for v in self.views[k]]
        return self._load(self.views[k])


@dataclass
class RenderResult:
    """What `render_split` produced: the views rendered, their statistics, and their images
    (``rgb`` read back from the folder's float colours, ``gt`` from the scene, one view at a
    time; a render with ``write=False`` keeps its ``rgb`` in memory instead)."""

    folder: Path
    views: list[int] = field(default_factory=list)  # indices within the split
    stats: dict = field(default_factory=dict)
    rgb: Sequence = ()  # [H, W, 3] float32 per view, clipped to [0, 1]
    gt: Sequence = ()  # ground truth [H, W, 3] per view (None on the render path)
    names: list[str] = field(default_factory=list)  # `view_name` of each view


def split_views(source: SceneRaySource, split: str, every: int = 1, limit: int | None = None):
    """The indices of every ``every``-th view of ``split`` ('path': the scene's render path),
    at most ``limit``; nothing is built yet (`view_rays`, `view_truth` build one view)."""
    scene = source.scene
    if split == "path":
        if scene.render_poses is None or not len(scene.render_poses):
            raise UserError(f"{scene.source}: this scene has no render path")
        count = len(scene.render_poses)
    else:
        if split not in scene.splits:
            raise UserError(
                f"split {split!r}: not in {scene.source} (has {', '.join(scene.splits)})"
            )
        count = source.num_views(split)
    views = list(range(0, count, every))[: limit or None]
    if not views:
        raise UserError(f"split {split!r} of {scene.source} has no views to render")
    return views


def view_rays(source: SceneRaySource, split: str, view: int):
    """The rays [H·W] of one view of ``split`` (on the CPU)."""
    if split == "path":
        return source.pose_rays(source.scene.render_poses[view])
    return source.view_rays(split, view)


def view_name(source: SceneRaySource, split: str, view: int) -> str:
    """What per-view rows and images are called: the stem of the view's source image
    (``r_12`` for Blender's ``test/r_12.png``), ``path_007`` on the render path, and
    ``<split>_003`` for a scene without image files."""
    scene = source.scene
    if split == "path":
        return f"path_{view:03d}"
    if scene.image_paths:
        return Path(scene.image_paths[int(scene.splits[split][view])]).stem
    return f"{split}_{view:03d}"


def view_truth(source: SceneRaySource, split: str, view: int) -> np.ndarray | None:
    """The ground truth [H, W, 3] float32 of one view (None on the render path)."""
    return None if split == "path" else source.view_image(split, view).numpy()


def rendered(source: SceneRaySource, folder: Path, split: str, views, stats) -> RenderResult:
    """A `RenderResult` over a render folder written earlier with its float colours."""
    return _result(source, Path(folder), split, views, stats)


def has_float_colours(folder: Path, views) -> bool:
    """Whether ``folder`` holds the float colours of every one of ``views``."""
    return all(float_path(folder, v).is_file() for v in views)


def _result(source, folder: Path, split: str, views, stats, kept=None, floats=True):
    """``kept``: the colours of a render that wrote no files; else read back from
    ``folder``: its float colours (``floats``), or for a render without them its 8-bit PNGs
    (enough for the video; metrics never read those)."""
    if kept is not None:
        rgb = kept
    elif floats:
        rgb = ViewImages(views, lambda v: read_rgb(folder, v))
    else:
        rgb = ViewImages(views, lambda v: read_png_rgb(folder, v))
    truth = ViewImages(views, lambda v: view_truth(source, split, v))
    names = [view_name(source, split, v) for v in views]
    return RenderResult(folder, list(views), stats, rgb, truth, names)


def float_path(folder: Path, view: int) -> Path:
    return Path(folder) / f"rgb_{view:03d}.npy"


def read_rgb(folder: Path, view: int) -> np.ndarray:
    """The float colours [H, W, 3] that `render_split` wrote for ``view`` (``save_float``)."""
    path = float_path(folder, view)
    if not path.is_file():
        raise ValueError(f"{path}: no float colours (render with save_float / --save-float)")
    return np.load(path, allow_pickle=False)


def read_png_rgb(folder: Path, view: int) -> np.ndarray:
    """The 8-bit colours [H, W, 3] of ``view`` as float32 in [0, 1] (what the video shows)."""
    import imageio.v3 as iio

    return iio.imread(Path(folder) / f"rgb_{view:03d}.png")[..., :3].astype(np.float32) / 255


def _write_view(folder: Path, i: int, rgb, depth, acc, near_far, exr: bool, floats: bool):
    write_png(folder / f"rgb_{i:03d}.png", rgb)
    if floats:
        write_npy(float_path(folder, i), rgb)
    else:  # stale colours of an earlier render must not pass for this one's
        float_path(folder, i).unlink(missing_ok=True)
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
    save_float: bool = True,
    on_view: Callable[[int, np.ndarray], None] | None = None,
    progress: Progress | None = None,
) -> RenderResult:
    """Render every ``every``-th view of ``split`` with ``options`` and (``write``) write the
    folder described in the module docstring (``stats["depth_exr"]``: EXRs written;
    ``save_float``: the float colours too, ``stats["float_colours"]``). ms/frame is the render
    alone (rays already on ``device``), per frame after one warm-up chunk, device
    synchronised. ``step``: the checkpoint rendered (stats; renders are reused by eval).
    ``on_view(view, rgb)`` gets each view's float colours [H, W, 3] as it is rendered;
    ``progress`` advances by one per view (this rank's views).
    Under torchrun each rank renders (and writes) its share of the views and rank 0 gathers
    them: its result holds every view, the video and ``stats.json``; the other ranks return
    their own views only. Without ``save_float`` a written result's ``rgb`` is the 8-bit
    PNGs read back.
    """
    scene = source.scene
    everything = split_views(source, split, every, limit)
    views = distributed.shard(everything)
    bg = None if source.background is None else source.background.to(device)
    k = scene.intrinsics[0]
    folder = Path(out_dir)
    exr = has_openimageio() and write
    floats = bool(save_float and write)
    chunk = cfg.render.chunk
    if views:  # warm-up
        first = view_rays(source, split, views[0])
        render_rays(model, first[: min(len(first), chunk)].to(device), bg, chunk, options)
        del first
    times, negatives, actual, out, kept = [], 0, [], None, []
    for i in views:  # one view at a time: its rays exist only while it renders
        rays = view_rays(source, split, i).to(device)  # not part of ms/frame
        synchronize(device)
        t0 = time.perf_counter()
        out = render_rays(model, rays, bg, chunk, options)
        synchronize(device)
        times.append(time.perf_counter() - t0)
        del rays
        negatives += int(out.totals.get("negative_sections", 0))
        actual.append(float(out.evals_per_ray_actual))
        rgb = out.rgb.clamp(0, 1).view(k.height, k.width, 3).cpu().numpy()
        if write:
            depth = out.depth.view(k.height, k.width).cpu().numpy()
            acc = out.acc.view(k.height, k.width).cpu().numpy()
            _write_view(folder, i, rgb, depth, acc, scene.view_near_far(0), exr, floats)
        else:
            kept.append(rgb)
        if on_view is not None:
            on_view(i, rgb)
        if progress is not None:
            progress.advance(info=f"{1e3 * times[-1]:.0f} ms/frame")
    meta = None
    if out is not None:
        meta = (
            out.settings.get("n_sections"),
            out.settings.get("sampler", False),
            out.evals_per_ray,
        )
    if distributed.active():
        # Images stay in the folder (every rank wrote its views before gathering); only
        # their numbers travel, and the in-memory colours of a render without files.
        parts = distributed.gather((views, kept, times, negatives, actual, meta))
        if parts is None:
            return _result(source, folder, split, views, {}, None if write else kept, floats)
        views, kept, times, actual = [], [], [], []
        for vs, ks, ts, _, act, m in parts:  # rank order = view order
            views += vs
            kept += ks
            times += ts
            actual += act
            meta = meta or m  # None from a rank without views
        negatives = sum(part[3] for part in parts)
    n_sections, sampler, evals = meta
    ms = 1e3 * np.array(times)
    stats = {
        "split": split,
        "views": len(everything),
        "every": every,
        "height": k.height,
        "width": k.width,
        "model": cfg.model,
        "n_sections": n_sections,
        "sampler": sampler,
        "evals_per_ray": evals,  # nominal
        "evals_per_ray_actual": float(np.mean(actual)),  # box misses, early termination
        "early_stop": getattr(options, "early_stop", 0.0),  # a model's own option (AutoInt)
        "negative_sections": negatives,
        "ms_per_frame_mean": float(ms.mean()),
        "ms_per_frame_std": float(ms.std()),
        "ms_per_frame": [round(float(t), 3) for t in ms],
        "device": str(device),
        "depth_exr": exr,
        "float_colours": floats,  # rgb_XXX.npy written: reusable by an evaluation
        "step": step,
        "stamps": stamps(device, cfg.train.seed),
    }
    result = _result(source, folder, split, views, stats, None if write else kept, floats)
    if not write:
        return result
    if split == "path":
        write_video(folder / "video.mp4", result.rgb, cfg.render.fps)
    write_json(folder / "stats.json", stats)
    return result
