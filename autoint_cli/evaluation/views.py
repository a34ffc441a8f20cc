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

from .. import distributed
from ..data.images import colorize_depth
from ..device import synchronize
from ..errors import UserError
from ..fileio import has_openimageio, write_exr, write_json, write_npy, write_png, write_video
from ..progress import Progress
from ..rays import SceneRaySource
from ..render.model import AS_TRAINED, RenderOptions, render_rays
from ..stamps import stamps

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


@dataclass(frozen=True)
class RenderRequest:
    """What to render of a split and what to keep of it.

    every, limit: every ``every``-th view of ``split``, at most ``limit``
    options: the model's render options; chunk: rays per batch (the run's ``render.chunk``)
    write: write the render folder (else keep the colours in memory); save_float: with the
        float colours (``rgb_XXX.npy``, `read_rgb`), what an evaluation may reuse
    fps: the render path's video; step: the checkpoint rendered (reuse checks it);
    model, seed: recorded in ``stats.json``

    Example: ``RenderRequest.for_run(run.cfg, "test", every=8, step=run.step)``.
    """

    split: str
    chunk: int
    every: int = 1
    limit: int | None = None
    options: RenderOptions = AS_TRAINED
    write: bool = True
    save_float: bool = True
    fps: float = 30.0
    step: int | None = None
    model: str = ""
    seed: int = 0

    @classmethod
    def for_run(cls, cfg, split: str, **kw) -> RenderRequest:
        """A request with a run config's chunk, fps, model name and seed (``kw`` the rest)."""
        kw = {"fps": cfg.render.fps, "model": cfg.model, "seed": cfg.train.seed, **kw}
        return cls(split, cfg.render.chunk, **kw)


@dataclass
class _Tally:
    """What the views rendered so far add up to (on this rank, until `gathered`)."""

    views: list[int] = field(default_factory=list)
    kept: list[np.ndarray] = field(default_factory=list)  # colours of a render without files
    seconds: list[float] = field(default_factory=list)
    actual: list[float] = field(default_factory=list)  # evaluations per ray made, per view
    negatives: int = 0  # AutoInt: sections with ΔΦσ < 0
    meta: tuple | None = None  # (n_sections, sampler, nominal evaluations per ray)

    def add(self, view: int, out, seconds: float) -> None:
        self.views.append(view)
        self.seconds.append(seconds)
        self.negatives += int(out.totals.get("negative_sections", 0))
        self.actual.append(float(out.evals_per_ray_actual))
        self.meta = (
            out.settings.get("n_sections"),
            out.settings.get("sampler", False),
            out.evals_per_ray,
        )

    def gathered(self) -> _Tally | None:
        """Every rank's tally on rank 0 (None on the others); itself without torchrun. Images
        stay in the folder (each rank wrote its own); only numbers travel, and the in-memory
        colours of a render without files."""
        if not distributed.active():
            return self
        parts = distributed.gather(self)
        if parts is None:
            return None
        total = _Tally()
        for part in parts:  # rank order = view order
            total.views += part.views
            total.kept += part.kept
            total.seconds += part.seconds
            total.actual += part.actual
            total.negatives += part.negatives
            total.meta = total.meta or part.meta  # None from a rank without views
        return total


def render_timed(model, rays, background, request: RenderRequest, device: torch.device):
    """(`RenderOutput`, seconds) of one view's rays [n] (already on ``device``): the render
    alone, device synchronised before and after."""
    synchronize(device)
    t0 = time.perf_counter()
    out = render_rays(model, rays, background, request.chunk, request.options)
    synchronize(device)
    return out, time.perf_counter() - t0


def render_stats(request: RenderRequest, tally: _Tally, total: int, k, device) -> dict:
    """``stats.json``: the views, model and setting, evaluations per ray and ms/frame."""
    n_sections, sampler, evals = tally.meta
    ms = 1e3 * np.array(tally.seconds)
    exr = has_openimageio() and request.write
    return {
        "split": request.split,
        "views": total,
        "every": request.every,
        "height": k.height,
        "width": k.width,
        "model": request.model,
        "n_sections": n_sections,
        "sampler": sampler,
        "evals_per_ray": evals,  # nominal
        "evals_per_ray_actual": float(np.mean(tally.actual)),  # box misses, early termination
        "early_stop": getattr(request.options, "early_stop", 0.0),  # a model's own (AutoInt)
        "negative_sections": tally.negatives,
        "ms_per_frame_mean": float(ms.mean()),
        "ms_per_frame_std": float(ms.std()),
        "ms_per_frame": [round(float(t), 3) for t in ms],
        "device": str(device),
        "depth_exr": exr,
        "float_colours": bool(request.save_float and request.write),  # reusable by an eval
        "step": request.step,
        "stamps": stamps(device, request.seed),
    }


def render_split(
    model: torch.nn.Module,
    source: SceneRaySource,
    request: RenderRequest,
    out_dir: Path,
    device: torch.device,
    on_view: Callable[[int, np.ndarray], None] | None = None,
    progress: Progress | None = None,
) -> RenderResult:
    """Render the views ``request`` names and (``request.write``) write the folder described
    in the module docstring. ms/frame is the render alone (rays already on ``device``), per
    frame after one warm-up chunk (`render_timed`). ``on_view(view, rgb)`` gets each view's
    float colours [H, W, 3] as it is rendered; ``progress`` advances by one per view (this
    rank's views).
    Under torchrun each rank renders (and writes) its share of the views and rank 0 gathers
    them: its result holds every view, the video and ``stats.json``; the other ranks return
    their own views only. Without ``save_float`` a written result's ``rgb`` is the 8-bit
    PNGs read back.

    Example: ``render_split(model, source, RenderRequest("test", 4096), out, device)``.
    """
    split, scene, folder = request.split, source.scene, Path(out_dir)
    everything = split_views(source, split, request.every, request.limit)
    views = distributed.shard(everything)
    bg = None if source.background is None else source.background.to(device)
    k = scene.intrinsics[0]
    exr = has_openimageio() and request.write
    floats = bool(request.save_float and request.write)
    if views:  # warm-up: one chunk
        first = view_rays(source, split, views[0])[: request.chunk].to(device)
        render_rays(model, first, bg, request.chunk, request.options)
        del first
    tally = _Tally()
    for i in views:  # one view at a time: its rays exist only while it renders
        rays = view_rays(source, split, i).to(device)  # not part of ms/frame
        out, seconds = render_timed(model, rays, bg, request, device)
        del rays
        tally.add(i, out, seconds)
        rgb = out.rgb.clamp(0, 1).view(k.height, k.width, 3).cpu().numpy()
        if request.write:
            depth = out.depth.view(k.height, k.width).cpu().numpy()
            acc = out.acc.view(k.height, k.width).cpu().numpy()
            _write_view(folder, i, rgb, depth, acc, scene.view_near_far(0), exr, floats)
        else:
            tally.kept.append(rgb)
        if on_view is not None:
            on_view(i, rgb)
        if progress is not None:
            progress.advance(info=f"{1e3 * seconds:.0f} ms/frame")
    kept = None if request.write else tally.kept
    total = tally.gathered()
    if total is None:  # a rank > 0: its own views
        return _result(source, folder, split, views, {}, kept, floats)
    stats = render_stats(request, total, len(everything), k, device)
    kept = None if request.write else total.kept
    result = _result(source, folder, split, total.views, stats, kept, floats)
    if request.write:
        if split == "path":
            write_video(folder / "video.mp4", result.rgb, request.fps)
        write_json(folder / "stats.json", stats)
    return result
