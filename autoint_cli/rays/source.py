"""Rays for training and rendering from a loaded scene (the adapter between datasets and the
radiance field: neither knows the other)."""

from __future__ import annotations

import numpy as np
import torch

from ..data.scene import SceneData
from ..errors import UserError
from .batcher import RayBatcher, scene_ndc
from .camera import pixel_rays
from .container import Rays


class SceneRaySource:
    """Random training rays and whole-view rays of a `SceneData`; with ``box`` [2, 3] (world
    min/max corner, non-NDC scenes) every ray's [near, far] is clipped to it.

    Training rays are built on the source's device (`to`; the CPU until moved), from images
    kept there; whole-view rays are built on the CPU, one view per call (callers move them,
    outside any timing, and drop them before asking for the next).

    With ``alpha`` [n_views, H, W] (the scene's straight alpha, `data.blender`'s
    ``keep_alpha``) every training pixel is composited over a random colour, drawn per ray
    from the caller's generator, instead of the scene's background: a pixel c over
    background b₀ with alpha a becomes c + (u − b₀)(1 − a) over u. Whole views keep the
    scene's background (what evaluation compares against).
    """

    def __init__(
        self, scene: SceneData, box: np.ndarray | None = None, alpha: np.ndarray | None = None
    ):
        if scene.background == "none" or scene.images.shape[-1] != 3:
            raise UserError(
                f"{scene.source}: training needs RGB images composited on a "
                "background (set data.background to white or black)"
            )
        if box is not None and scene.ndc:
            raise UserError(f"{scene.source}: data.aabb needs world-space rays (not NDC/LLFF)")
        self.scene = scene
        self.box = None if box is None else torch.as_tensor(np.asarray(box), dtype=torch.float32)
        self.background = torch.ones(3) if scene.background == "white" else None
        self.random_background = alpha is not None
        self.ndc = scene_ndc(scene)
        images = None
        if alpha is not None:  # the alpha travels as a 4th channel of the training images
            if np.shape(alpha) != scene.images.shape[:3]:
                raise ValueError(f"alpha {np.shape(alpha)} does not match the images")
            idx = scene.splits["train"]
            a = np.asarray(alpha, scene.images.dtype)[idx, ..., None]
            images = np.concatenate([scene.images[idx, ..., :3], a], -1)
        self.batcher = RayBatcher.from_scene(scene, "train", self.box, images=images)

    def to(self, device: torch.device) -> SceneRaySource:
        """Build training rays on ``device`` (images, box and background kept there); returns
        self. Whole-view rays stay on the CPU."""
        self.batcher.to(device)
        self.background = None if self.background is None else self.background.to(device)
        return self

    def num_views(self, split: str) -> int:
        return int(len(self.scene.splits.get(split, ())))

    def sample(
        self, n: int, generator: torch.Generator
    ) -> tuple[Rays, torch.Tensor, torch.Tensor | None]:
        """``n`` random training rays drawn with ``generator``, their colours [n, 3] and the
        background those are composited on: the scene's ([3], or None for black), or with
        alpha a random colour per ray [n, 3]."""
        rays, pixels = self.batcher.sample(n, generator)
        rgb = pixels[:, :3].float()
        if not self.random_background:
            return rays, rgb, self.background
        u = torch.rand(n, 3, generator=generator, device=generator.device).to(rgb.device)
        base = 0.0 if self.background is None else self.background
        return rays, rgb + (u - base) * (1 - pixels[:, 3:].float()), u

    def pose_rays(self, c2w: np.ndarray, view: int = 0) -> Rays:
        """All rays (row-major) of a camera pose with the intrinsics and near/far of ``view``."""
        k = self.scene.intrinsics[view]
        origins, directions = pixel_rays(k.height, k.width, k, c2w)
        near, far = self.scene.view_near_far(view)
        up = torch.as_tensor(np.asarray(c2w)[:3, 1], dtype=directions.dtype)
        return Rays.from_world(
            origins.reshape(-1, 3), directions.reshape(-1, 3), up, near, far, self.ndc, self.box
        )

    def view(self, split: str, index: int) -> tuple[Rays, torch.Tensor]:
        """Rays [H·W] and image [H, W, 3] of view ``index`` of ``split``."""
        return self.view_rays(split, index), self.view_image(split, index)

    def view_rays(self, split: str, index: int) -> Rays:
        i = int(self.scene.splits[split][index])
        return self.pose_rays(self.scene.poses[i], i)

    def view_image(self, split: str, index: int) -> torch.Tensor:
        """The ground truth [H, W, 3] float32 of view ``index`` of ``split``."""
        i = int(self.scene.splits[split][index])
        return torch.as_tensor(self.scene.images[i][..., :3], dtype=torch.float32)
