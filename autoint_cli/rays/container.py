"""The ray container every model renders: what the data side hands the render side."""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor, nn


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
