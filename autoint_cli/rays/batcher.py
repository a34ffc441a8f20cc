"""Random training rays across the images of a scene, built on the training device."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from ..data.scene import SceneData
from .camera import _as_tensor, rays_at
from .container import NdcCamera, Rays


class RayBatcher:
    """Random rays across all training images, computed on the fly.

    Only the images themselves live in memory ([n, H, W, C]), on ``device``; each batch draws
    (view, row, col) uniformly with replacement from the caller's generator (the trainer's,
    on ``device``, so it is checkpointed with the run) and builds just those rays there, so a
    GPU step copies nothing from the host and never waits for it.

    Args:
        images: Tensor | ndarray  # [n, H, W, C]
        poses: Tensor | ndarray  # [n, 4, 4] camera-to-world
        intrinsics: list[Intrinsics] | Tensor  # n entries, or [n, 4] (fx, fy, cx, cy)
        near, far: float | Tensor  # scalars or [n]
        ndc: map rays to NDC (`Rays.from_world`); near/far then apply in NDC (LLFF: 0 and 1)
        box: Tensor  # [2, 3] clip every ray's [near, far] to this world box (not with NDC)

    Example::

        batcher = RayBatcher.from_scene(scene, "train")
        rays, rgb = batcher.sample(1024, torch.Generator().manual_seed(0))
        rays.origins.shape, rgb.shape  # (1024, 3), (1024, 3)
    """

    def __init__(
        self,
        images,
        poses,
        intrinsics,
        near,
        far,
        ndc: NdcCamera | None = None,
        box: Tensor | None = None,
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
        self.box = None if box is None else _as_tensor(box, torch.float32, self.device)
        self.n_views, self.ndc, self.pixel_center = n, ndc, pixel_center
        if ndc is not None and not torch.allclose(self.intrinsics[:, 0], self.intrinsics[0, 0]):
            raise ValueError("NDC needs one focal length shared by all views")

    def to(self, device: str | torch.device) -> RayBatcher:
        """Move the images and per-view tensors to ``device`` (in place). Returns self."""
        device = torch.device(device)
        for name in ("images", "poses", "intrinsics", "near", "far", "box"):
            if getattr(self, name) is not None:
                setattr(self, name, getattr(self, name).to(device))
        self.device = device
        return self

    @classmethod
    def from_scene(
        cls, scene: SceneData, split: str = "train", box=None, images=None, **kwargs
    ) -> RayBatcher:
        """Batcher over one split of a loaded scene, in NDC when the scene is; ``images``
        [n_split, H, W, C] replaces the split's images (e.g. with alpha as a 4th channel)."""
        idx = scene.splits[split]
        near = scene.near if np.isscalar(scene.near) else np.asarray(scene.near)[idx]
        far = scene.far if np.isscalar(scene.far) else np.asarray(scene.far)[idx]
        if images is None:
            images = scene.images if len(idx) == len(scene) else scene.images[idx]
        intrinsics = [scene.intrinsics[i] for i in idx]
        return cls(images, scene.poses[idx], intrinsics, near, far, scene_ndc(scene), box, **kwargs)

    def sample(self, n: int, generator: torch.Generator) -> tuple[Rays, Tensor]:
        """``n`` rays drawn with ``generator`` and their pixels' colours [n, C]."""
        g, hw = generator, self.H * self.W
        flat = torch.randint(self.n_views * hw, (n,), generator=g, device=g.device)
        flat = flat.to(self.device)
        view, rem = flat // hw, flat % hw
        row, col = rem // self.W, rem % self.W
        c2w = self.poses[view]
        origins, directions = rays_at(
            row, col, self.intrinsics[view], c2w, pixel_center=self.pixel_center
        )
        rays = Rays.from_world(
            origins, directions, c2w[:, :3, 1], self.near[view], self.far[view], self.ndc,
            self.box,
        )  # fmt: skip
        return rays, self.images[view, row, col]


def scene_ndc(scene: SceneData) -> NdcCamera | None:
    """The scene's NDC camera (None: the scene is not rendered in NDC)."""
    if not scene.ndc:
        return None
    return NdcCamera(scene.height, scene.width, scene.intrinsics[0].focal_x, scene.ndc_near)
