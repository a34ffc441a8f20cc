"""Random training rays across the images of a scene, built on the training device."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ..data.scene import SceneData
from ..device import make_generator
from .camera import _as_tensor, ndc_rays, rays_at


@dataclass
class RayBatch:
    """One batch of training rays (all on the batcher's device)."""

    origins: Tensor  # [n_rays, 3] world (or NDC when the batcher maps to NDC)
    directions: Tensor  # [n_rays, 3] unnormalised (camera z = −1), or NDC
    viewdirs: Tensor  # [n_rays, 3] unit world-space directions (pre-NDC)
    up: Tensor  # [n_rays, 3] camera up axis in world space (for ray_orientation)
    rgb: Tensor  # [n_rays, C] target colour (C = 3, or 4 with alpha)
    near: Tensor  # [n_rays]
    far: Tensor  # [n_rays]
    view: Tensor  # [n_rays] int64 index into the batcher's images
    row: Tensor  # [n_rays] int64
    col: Tensor  # [n_rays] int64


class RayBatcher:
    """Random rays across all training images, computed on the fly.

    Only the images themselves live in memory ([n, H, W, C]), on ``device``; each batch draws
    (view, row, col) indices — uniformly with replacement from a seeded generator on ``device``,
    or from a scrambled Sobol sequence over the (view, row, col) cube — and builds just those
    rays there, so a GPU step copies nothing from the host and never waits for it.

    Args:
        images: Tensor | ndarray  # [n, H, W, C]
        poses: Tensor | ndarray  # [n, 4, 4] camera-to-world
        intrinsics: list[Intrinsics] | Tensor  # n entries, or [n, 4] (fx, fy, cx, cy)
        near, far: float | Tensor  # scalars or [n]
        ndc: map rays to NDC with ``ndc_rays(H, W, focal, ndc_near, ...)``; near/far then apply
            in NDC (LLFF: 0 and 1)

    Example::

        batcher = RayBatcher.from_scene(scene, "train", batch_size=1024, seed=0)
        batch = batcher.sample()
        batch.origins.shape, batch.rgb.shape  # (1024, 3), (1024, 3)
    """

    def __init__(
        self,
        images,
        poses,
        intrinsics,
        near,
        far,
        batch_size: int = 4096,
        seed: int = 0,
        sobol: bool = False,
        ndc: bool = False,
        ndc_near: float = 1.0,
        pixel_center: bool = True,
        device: str | torch.device = "cpu",
    ):
        self.device = torch.device(device)
        self.images = _as_tensor(images, device=self.device)
        self.poses = _as_tensor(poses, torch.float32, self.device)
        n, self.H, self.W = self.images.shape[:3]
        if not isinstance(intrinsics, Tensor):
            intrinsics = [[k.focal_x, k.focal_y, k.cx, k.cy] for k in intrinsics]
        self.intrinsics = _as_tensor(intrinsics, torch.float32, self.device).reshape(n, 4)
        self.near = _as_tensor(near, torch.float32, self.device).expand(n).contiguous()
        self.far = _as_tensor(far, torch.float32, self.device).expand(n).contiguous()
        self.n_views = n
        self.batch_size, self.seed = batch_size, seed
        self.ndc, self.ndc_near, self.pixel_center = ndc, ndc_near, pixel_center
        self.generator = make_generator(self.device, seed)
        self.sobol = torch.quasirandom.SobolEngine(3, scramble=True, seed=seed) if sobol else None
        if ndc and not torch.allclose(self.intrinsics[:, 0], self.intrinsics[0, 0]):
            raise ValueError("NDC needs one focal length shared by all views")
        self.focal = float(self.intrinsics[0, 0])  # read once: no device→host wait per batch

    def to(self, device: str | torch.device) -> RayBatcher:
        """Move the images and per-view tensors to ``device`` (in place); a new device gets a
        new generator seeded as at construction. Returns self."""
        device = torch.device(device)
        if device != self.device:
            for name in ("images", "poses", "intrinsics", "near", "far"):
                setattr(self, name, getattr(self, name).to(device))
            self.device = device
            self.generator = make_generator(device, self.seed)
        return self

    @classmethod
    def from_scene(cls, scene: SceneData, split: str = "train", **kwargs) -> RayBatcher:
        """Batcher over one split of a loaded scene (NDC as the scene says)."""
        idx = scene.splits[split]
        near = scene.near if np.isscalar(scene.near) else np.asarray(scene.near)[idx]
        far = scene.far if np.isscalar(scene.far) else np.asarray(scene.far)[idx]
        kwargs.setdefault("ndc", scene.ndc)
        kwargs.setdefault("ndc_near", scene.ndc_near)
        images = scene.images if len(idx) == len(scene) else scene.images[idx]
        return cls(
            images, scene.poses[idx], [scene.intrinsics[i] for i in idx], near, far, **kwargs
        )

    def _indices(self, b: int) -> tuple[Tensor, Tensor, Tensor]:
        if self.sobol is not None:
            u = self.sobol.draw(b).to(torch.float64)  # SobolEngine draws on the CPU only
            sizes = torch.tensor([self.n_views, self.H, self.W], dtype=torch.float64)
            idx = (u * sizes).long().clamp_max((sizes - 1).long()).to(self.device)
            return idx[:, 0], idx[:, 1], idx[:, 2]
        g = self.generator
        flat = torch.randint(self.n_views * self.H * self.W, (b,), generator=g, device=g.device)
        flat = flat.to(self.device)
        view, rem = flat // (self.H * self.W), flat % (self.H * self.W)
        return view, rem // self.W, rem % self.W

    def sample(self, batch_size: int | None = None) -> RayBatch:
        """Draw one batch (``batch_size`` rays, default the batcher's)."""
        view, row, col = self._indices(batch_size or self.batch_size)
        c2w = self.poses[view]
        origins, directions = rays_at(
            row, col, self.intrinsics[view], c2w, pixel_center=self.pixel_center
        )
        viewdirs = directions / directions.norm(dim=-1, keepdim=True)
        if self.ndc:
            origins, directions = ndc_rays(
                self.H, self.W, self.focal, self.ndc_near, origins, directions
            )
        return RayBatch(
            origins=origins,
            directions=directions,
            viewdirs=viewdirs,
            up=c2w[:, :3, 1],
            rgb=self.images[view, row, col],
            near=self.near[view],
            far=self.far[view],
            view=view,
            row=row,
            col=col,
        )

    def __iter__(self):
        while True:
            yield self.sample()
