"""Rays: everything between a camera and a radiance field (no networks here).

Vocabulary (shapes nerfacc-style; ``n_rays`` rays in a batch)::

    o, origins     [n_rays, 3]  ray origins (camera centres; NDC: on the plane z = −1)
    d, directions  [n_rays, 3]  ray directions; a point on a ray is x = o + t·d
    near, far      [n_rays]     the ray-parameter interval [near, far] that is rendered
    t, posts       [n_rays, n+1] section endpoints near = t_0 < t_1 < … < t_n = far
    viewdirs       [n_rays, 3]  unit world-space direction (before NDC): a field's view input
    orientation    [n_rays, 6]  the paper's view code: direction and camera roll
    up             [n_rays, 3]  camera up axis ``c2w[:3, 1]`` in world space
    c2w            [4, 4]       camera-to-world, OpenGL axes (x right, y up, looks along −z)
    rgb            [n_rays, 3]  target colour of each ray's pixel

t is measured in units of ‖d‖. Camera rays (`pixel_rays`, `rays_at`) have camera-frame z = −1,
so their t is depth along the optical axis; the rays handed to a model (`Rays`, built by
`SceneRaySource`) have unit d, so t is metric distance, except in **NDC** (LLFF's forward-facing
scenes): NeRF's normalised device coordinates (`ndc_rays`), where t ∈ [0, 1] covers depth
near → ∞ and d is not unit.

Modules: `camera` (pixel rays, NDC, orientation code), `container` (`Rays`, the one ray
container, and `Rays.from_world`, the one conversion from camera rays to it), `box` (ray–box
clipping), `batcher` (random training rays on the training device), `source`
(`SceneRaySource`: training rays and, one view at a time, whole-view rays of a loaded scene).
"""

from .batcher import RayBatcher
from .box import ray_box
from .camera import camera_directions, ndc_rays, pixel_rays, ray_orientation, rays_at
from .container import NdcCamera, Rays
from .source import SceneRaySource

__all__ = [
    "NdcCamera",
    "RayBatcher",
    "Rays",
    "SceneRaySource",
    "camera_directions",
    "ndc_rays",
    "pixel_rays",
    "ray_box",
    "ray_orientation",
    "rays_at",
]
