"""`Rays`, the one ray container: what the data side hands a model to render.

A model renders ``o + t·d`` for t ∈ [near, far] per ray; ``viewdirs`` and ``orientation`` are
its view inputs. `Rays.from_world` is the one conversion from camera rays (world space,
camera-frame z = −1 directions) to these: training batches (`RayBatcher`) and whole views
(`SceneRaySource`) both go through it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from .box import ray_box
from .camera import ndc_rays, ray_orientation


@dataclass(frozen=True)
class NdcCamera:
    """What NeRF's NDC mapping needs of a scene's cameras (one focal length for all views)."""

    height: int
    width: int
    focal: float
    near: float = 1.0  # the NDC near plane (LLFF: 1)


@dataclass
class Rays:
    """A batch of rays. ``directions`` need not be unit length: t is measured in units of |d|
    (unit directions for Blender/DeepVoxels, NDC directions for LLFF)."""

    origins: Tensor  # [n_rays, 3]
    directions: Tensor  # [n_rays, 3]
    near: Tensor  # [n_rays]
    far: Tensor  # [n_rays]
    orientation: Tensor  # [n_rays, 6] ray-orientation code (zeros when unused)
    viewdirs: Tensor | None = None  # [n_rays, 3] unit world direction (pre-NDC); None: d/‖d‖

    @classmethod
    def from_world(
        cls,
        origins: Tensor,
        directions: Tensor,
        up: Tensor,
        near,
        far,
        ndc: NdcCamera | None = None,
        box: Tensor | None = None,
    ) -> Rays:
        """The rays a model renders, from world-space camera rays.

        Args:
            origins, directions: Tensor  # [n_rays, 3] world rays, any direction length
            up: Tensor  # [n_rays, 3] or [3] camera up axis (for the orientation code)
            near, far: float | Tensor  # scalars or [n_rays], t of ``directions`` as given
            ndc: map to NeRF's NDC (LLFF); near/far then are NDC t (0 and 1)
            box: Tensor  # [2, 3] world min/max corner: clip [near, far] to it (not with NDC)
        Without ``ndc`` the directions become unit length, so t is metric distance and σ has
        the same units across the field of view. The orientation code and ``viewdirs`` come
        from the world direction before NDC, the code with the camera up. With ``box`` rays
        that miss it get near = far. Every tensor is float32.
        """
        n = origins.shape[0]
        orientation = ray_orientation(directions, up.expand(n, 3))
        viewdirs = directions / directions.norm(dim=-1, keepdim=True)  # world, before NDC
        if ndc is not None:
            origins, directions = ndc_rays(
                ndc.height, ndc.width, ndc.focal, ndc.near, origins, directions
            )
        else:
            directions = viewdirs
        near_t = torch.as_tensor(near, dtype=torch.float32).expand(n).contiguous()
        far_t = torch.as_tensor(far, dtype=torch.float32).expand(n).contiguous()
        if box is not None:
            near_t, far_t = ray_box(origins.float(), directions.float(), box, near_t, far_t)
        return cls(
            origins.float(),
            directions.float(),
            near_t,
            far_t,
            orientation.float(),
            viewdirs.float(),
        )

    def __len__(self) -> int:
        return self.origins.shape[0]

    def _map(self, fn) -> Rays:
        values = (getattr(self, f) for f in self.__dataclass_fields__)
        return Rays(*(None if v is None else fn(v) for v in values))

    def __getitem__(self, idx) -> Rays:
        return self._map(lambda v: v[idx])

    def to(self, device) -> Rays:
        """Every tensor ``.to(device)`` (a dtype works too)."""
        return self._map(lambda v: v.to(device))

    def view_directions(self) -> Tensor:
        """Unit world-space directions [n_rays, 3] (NeRF's ``viewdirs``): ``viewdirs`` when
        set (NDC rays), else the normalised ``directions``."""
        if self.viewdirs is not None:
            return self.viewdirs
        return nn.functional.normalize(self.directions, dim=-1)
