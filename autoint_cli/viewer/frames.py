"""One frame of a model at any camera: what the viewer shows and what its benchmark times.

Everything here goes through the model contract (``model.render`` via `render_rays`) and the
rays layer, so it renders every registered model as `autoint render` does.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import torch

from ..data.scene import Intrinsics
from ..rays import Rays, SceneRaySource, pixel_rays
from ..render.model import RenderOptions, render_rays

OUTPUTS = ("rgb", "depth", "evaluations per ray", "error")  # what a frame can show


@dataclass
class Frame:
    """A rendered frame [height × width] and what it cost."""

    rgb: np.ndarray  # [H, W, 3] float32 in [0, 1]
    depth: np.ndarray  # [H, W] float32 expected depth (t of the rays)
    acc: np.ndarray  # [H, W] float32 accumulated opacity
    evals: np.ndarray | None  # [H, W] float32 network evaluations per ray (None: not asked)
    seconds: float  # wall-clock of the render (rays built, rendered, copied back)
    evals_per_ray: int  # nominal
    evals_per_ray_actual: float  # mean over the rays of the evaluations made
    n_sections: int | None  # None: the model has no sections
    sampler: bool  # whether a learned sampler placed the sections

    @property
    def height(self) -> int:
        return self.rgb.shape[0]

    @property
    def width(self) -> int:
        return self.rgb.shape[1]


def camera_rays(source: SceneRaySource, c2w: np.ndarray, k: Intrinsics) -> Rays:
    """Rays [k.height·k.width] (row-major) of camera ``c2w`` [4, 4] (OpenGL axes) with
    intrinsics ``k``, on the CPU, with the scene's near/far, NDC mapping and box (as its views).

    Example::

        rays = camera_rays(run.source, run.source.scene.poses[0], fov_intrinsics(0.7, 64, 64))
        len(rays)  # 4096
    """
    origins, directions = pixel_rays(k.height, k.width, k, np.asarray(c2w, np.float32))
    near, far = source.scene.view_near_far(0)
    up = torch.as_tensor(np.asarray(c2w, np.float32)[:3, 1])
    return Rays.from_world(
        origins.reshape(-1, 3), directions.reshape(-1, 3), up, near, far, source.ndc, source.box
    )


def render_frame(
    model: torch.nn.Module,
    source: SceneRaySource,
    c2w: np.ndarray,
    k: Intrinsics,
    options: RenderOptions,
    device: torch.device,
    chunk: int = 4096,
    evals_map: bool = False,
) -> Frame:
    """Render camera ``c2w`` [4, 4] with intrinsics ``k`` through ``model.render``.

    ``evals_map``: also the evaluations per ray [H, W]; the model reports their mean per call,
    so each image row is rendered alone and its evaluations are spread over the row's rays
    that reach the scene (a ray with an empty interval costs none): exact per row, and per ray
    wherever a row's rays cost the same (no early termination).

    Example::

        frame = render_frame(run.model, run.source, pose, k, run.options(8), run.device)
        frame.rgb.shape, frame.seconds  # (64, 64, 3), 0.05
    """
    start = time.perf_counter()
    rays = camera_rays(source, c2w, k).to(device)
    bg = None if source.background is None else source.background.to(device)
    step = k.width if evals_map else len(rays)  # one call per row, or one for the frame
    outs, counts = [], []
    with torch.no_grad():
        for i in range(0, len(rays), step):
            part = rays[i : i + step]
            out = render_rays(model, part, bg, chunk, options)
            outs.append(out)
            if evals_map:
                counts.append(_spread(float(out.evals_per_ray_actual) * len(part), part))
    rgb = torch.cat([o.rgb for o in outs]).clamp(0, 1).float().cpu().numpy()
    depth = torch.cat([o.depth for o in outs]).float().cpu().numpy()
    acc = torch.cat([o.acc for o in outs]).float().cpu().numpy()
    actual = sum(float(o.evals_per_ray_actual) * len(o.rgb) for o in outs)
    shape = (k.height, k.width)
    return Frame(
        rgb.reshape(*shape, 3),
        depth.reshape(shape),
        acc.reshape(shape),
        np.concatenate(counts).reshape(shape) if evals_map else None,
        time.perf_counter() - start,
        outs[0].evals_per_ray,
        actual / len(rays),
        outs[0].settings.get("n_sections"),
        bool(outs[0].settings.get("sampler", False)),
    )


def _spread(total: float, rays: Rays) -> np.ndarray:
    """``total`` evaluations [n] shared by the rays of ``rays`` with near < far."""
    hit = (rays.far > rays.near).float().cpu().numpy()
    return hit * (total / max(hit.sum(), 1.0)) if hit.any() else np.zeros(len(rays), np.float32)


def colorize(values: np.ndarray, low: float, high: float, cmap: str = "turbo") -> np.ndarray:
    """A heat map [H, W, 3] uint8 of ``values`` [H, W] on the scale ``low``..``high``.

    Example::

        colorize(frame.depth, 2.0, 6.0)  # near: blue, far: red
    """
    from matplotlib import colormaps

    span = max(high - low, 1e-12)
    unit = np.clip((np.nan_to_num(values) - low) / span, 0.0, 1.0)
    return (colormaps[cmap](unit)[..., :3] * 255 + 0.5).astype(np.uint8)


def error_map(pred: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, float]:
    """(mean |pred − truth| over the channels [H, W], PSNR in dB) of colours [H, W, 3]."""
    diff = pred.astype(np.float64) - truth[..., :3].astype(np.float64)
    mse = float(np.mean(diff**2))
    psnr = 10.0 * math.log10(1.0 / mse) if mse > 0 else math.inf
    return np.abs(diff).mean(-1).astype(np.float32), psnr


def to_uint8(rgb: np.ndarray) -> np.ndarray:
    """Colours [H, W, 3] in [0, 1] → uint8."""
    return (np.clip(rgb, 0.0, 1.0) * 255 + 0.5).astype(np.uint8)
