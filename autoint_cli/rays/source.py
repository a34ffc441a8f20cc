"""Rays for training and rendering from a loaded scene (the adapter between datasets and the
radiance field: neither knows the other)."""

from __future__ import annotations

import numpy as np
import torch

from ..data.scene import SceneData
from ..errors import UserError
from .batcher import RayBatcher
from .box import ray_box
from .camera import ndc_rays, pixel_rays, ray_orientation
from .container import Rays


class SceneRaySource:
    """Random training rays and whole-view rays of a `SceneData`; with ``box`` [2, 3] (world
    min/max corner, non-NDC scenes) every ray's [near, far] is clipped to it.

    Training rays are built on the source's device (`to`; the CPU until moved), from images
    kept there; whole-view rays are built on the CPU (callers move them, outside any timing).
    """

    def __init__(self, scene: SceneData, box: np.ndarray | None = None):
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
        # ndc=False: field_rays applies NDC itself, after the orientation code is taken
        self.batcher = RayBatcher.from_scene(scene, "train", ndc=False)
        self.focal = scene.intrinsics[0].focal_x

    def to(self, device: torch.device) -> SceneRaySource:
        """Keep the training images, the box and the background on ``device``; returns self."""
        self.batcher.to(device)
        self.box = None if self.box is None else self.box.to(device)
        self.background = None if self.background is None else self.background.to(device)
        return self

    def field_rays(self, origins, directions, up, near, far) -> Rays:
        """The one conversion from world rays (origins, directions [n, 3], camera up [n, 3] or
        [3], near/far scalars or [n]) to the `Rays` models render.

        Non-NDC scenes: unit directions, so t is metric distance and σ has consistent units
        across the field of view. NDC scenes (LLFF): NeRF's NDC rays, t ∈ [near, far] = [0, 1].
        The orientation code and ``viewdirs`` (NeRF's view input) come from the world-space
        direction (before NDC), the code with the camera up. With the source's box (non-NDC
        only) [near, far] is clipped to the box per ray, misses get near = far.
        """
        n, scene = origins.shape[0], self.scene
        orientation = ray_orientation(directions, up.expand(n, 3))
        viewdirs = directions / directions.norm(dim=-1, keepdim=True)  # world, before NDC
        if scene.ndc:
            origins, directions = ndc_rays(
                scene.height, scene.width, self.focal, scene.ndc_near, origins, directions
            )
        else:
            directions = viewdirs
        near_t = torch.as_tensor(near, dtype=torch.float32).expand(n).contiguous()
        far_t = torch.as_tensor(far, dtype=torch.float32).expand(n).contiguous()
        if self.box is not None:
            near_t, far_t = ray_box(origins.float(), directions.float(), self.box, near_t, far_t)
        return Rays(
            origins.float(),
            directions.float(),
            near_t,
            far_t,
            orientation.float(),
            viewdirs.float(),
        )

    def num_views(self, split: str) -> int:
        return int(len(self.scene.splits.get(split, ())))

    def sample(self, n: int, generator: torch.Generator) -> tuple[Rays, torch.Tensor]:
        self.batcher.generator = generator  # one generator (on the device): checkpointed
        b = self.batcher.sample(n)
        rays = self.field_rays(b.origins, b.directions, b.up, b.near, b.far)
        return rays, b.rgb[:, :3].float()

    def pose_rays(self, c2w: np.ndarray, view: int = 0) -> Rays:
        """All rays (row-major) of a camera pose with the intrinsics and near/far of ``view``."""
        k = self.scene.intrinsics[view]
        origins, directions = pixel_rays(k.height, k.width, k, c2w)
        near, far = self.scene.view_near_far(view)
        up = torch.as_tensor(np.asarray(c2w)[:3, 1], dtype=directions.dtype)
        return self.field_rays(origins.reshape(-1, 3), directions.reshape(-1, 3), up, near, far)

    def view(self, split: str, index: int) -> tuple[Rays, torch.Tensor]:
        i = int(self.scene.splits[split][index])
        image = torch.as_tensor(self.scene.images[i][..., :3], dtype=torch.float32)
        return self.pose_rays(self.scene.poses[i], i), image
