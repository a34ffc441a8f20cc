"""Camera rays: pixel rays, NeRF's NDC mapping and the paper's 6-D ray orientation (random
training batches: `autoint_cli.rays.batcher`).

Conventions. Cameras are camera-to-world [4, 4] in OpenGL axes (x right, y up, looks along −z).
A pixel (row, col) has its centre at image coordinates (col + 0.5, row + 0.5) with (0, 0) the
top-left corner; ``pixel_center=False`` gives the NeRF/official-AutoInt corner convention
(col, row). The camera-frame direction is ``((u − cx)/fx, −(v − cy)/fy, −1)``.

**Directions are unnormalised by default**: their camera-frame z is −1, so the ray parameter t
is *depth along the optical axis* and a dataset's near/far (Blender 2/6, LLFF bounds) are t
values, as in NeRF. The renderer integrates over this t (dt, not metric distance): a density
integrated against t must be multiplied by ``‖d‖`` to get metric optical depth. ``normalize=True``
(or the batch's ``viewdirs``) gives unit directions, for which t is metric distance.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from ..data.scene import Intrinsics


def _as_tensor(x, dtype=None, device=None) -> Tensor:
    if isinstance(x, Tensor):
        return x.to(dtype=dtype or x.dtype, device=device or x.device)
    return torch.as_tensor(np.asarray(x), dtype=dtype or torch.float32, device=device)


def camera_directions(
    rows: Tensor, cols: Tensor, intrinsics: Tensor, pixel_center: bool = True
) -> Tensor:
    """Camera-frame ray directions (z = −1) of pixels.

    Args:
        rows, cols: Tensor  # [...] pixel indices (any float/int dtype)
        intrinsics: Tensor  # [..., 4] (fx, fy, cx, cy), broadcast against rows
    Returns:
        Tensor  # [..., 3]

    Example::

        camera_directions(torch.tensor([0.]), torch.tensor([0.]), torch.tensor([10., 10, 2, 2]))
        # tensor([[-0.1500, 0.1500, -1.0000]])
    """
    off = 0.5 if pixel_center else 0.0
    fx, fy, cx, cy = intrinsics.unbind(-1)
    x = (cols + off - cx) / fx
    y = -(rows + off - cy) / fy
    return torch.stack([x, y, -torch.ones_like(x)], -1)


def rays_at(
    rows: Tensor,
    cols: Tensor,
    intrinsics: Tensor,
    c2w: Tensor,
    pixel_center: bool = True,
    normalize: bool = False,
) -> tuple[Tensor, Tensor]:
    """World-space rays of arbitrary pixels, each with its own camera.

    Args:
        rows, cols: Tensor  # [n_rays]
        intrinsics: Tensor  # [n_rays, 4] or [4] (fx, fy, cx, cy)
        c2w: Tensor  # [n_rays, 4, 4] or [4, 4] camera-to-world
    Returns:
        origins: Tensor  # [n_rays, 3] camera centres
        directions: Tensor  # [n_rays, 3] unnormalised (camera z = −1) unless ``normalize``
    """
    dirs = camera_directions(rows.to(c2w.dtype), cols.to(c2w.dtype), intrinsics, pixel_center)
    directions = torch.einsum("...ij,...j->...i", c2w[..., :3, :3], dirs)
    if normalize:
        directions = directions / directions.norm(dim=-1, keepdim=True)
    origins = c2w[..., :3, 3].expand(directions.shape)
    return origins, directions


def pixel_rays(
    H: int,
    W: int,
    intrinsics: Intrinsics,
    c2w,
    pixel_center: bool = True,
    normalize: bool = False,
) -> tuple[Tensor, Tensor]:
    """Rays through every pixel of one image.

    Args:
        H, W: image size in pixels
        intrinsics: focal lengths and principal point for that size
        c2w: Tensor | ndarray  # [4, 4] (or [3, 4]) camera-to-world, OpenGL axes
        pixel_center: +0.5 pixel offset (default) or NeRF's corner convention
        normalize: unit directions instead of camera-z = −1 directions
    Returns:
        origins: Tensor  # [H, W, 3]
        directions: Tensor  # [H, W, 3], dtype of ``c2w`` (float32 for numpy input)

    Example::

        k = Intrinsics(focal_x=100., focal_y=100., cx=32., cy=32., height=64, width=64)
        o, d = pixel_rays(64, 64, k, torch.eye(4))
        d[0, 0]  # tensor([-0.3150, 0.3150, -1.0000])
    """
    c2w = _as_tensor(c2w)
    rows, cols = torch.meshgrid(
        torch.arange(H, dtype=c2w.dtype, device=c2w.device),
        torch.arange(W, dtype=c2w.dtype, device=c2w.device),
        indexing="ij",
    )
    k = torch.tensor(
        [intrinsics.focal_x, intrinsics.focal_y, intrinsics.cx, intrinsics.cy],
        dtype=c2w.dtype,
        device=c2w.device,
    )
    return rays_at(rows, cols, k, c2w[:3, :4], pixel_center, normalize)


def ndc_rays(
    H: int, W: int, focal: float, near: float, origins: Tensor, directions: Tensor
) -> tuple[Tensor, Tensor]:
    """NeRF's ``ndc_rays``, exactly: shift origins to the plane z = −near, then project with
    x scaled by W and y by H (the official AutoInt code swaps H and W).

    With unnormalised world directions, the returned NDC ray ``o' + t'·d'`` covers depth
    ``near → ∞`` for ``t' ∈ [0, 1)``.

    Args:
        origins, directions: Tensor  # [..., 3] world rays (camera looks along −z)
    Returns:
        origins, directions: Tensor  # [..., 3] in NDC

    Example::

        o, d = ndc_rays(378, 504, 407.6, 1.0, rays_o, rays_d)  # LLFF fern at factor 8
    """
    t = -(near + origins[..., 2]) / directions[..., 2]
    o = origins + t[..., None] * directions
    ax, ay = -2.0 * focal / W, -2.0 * focal / H  # = −1 / (W / (2 f)), −1 / (H / (2 f))
    o0 = ax * o[..., 0] / o[..., 2]
    o1 = ay * o[..., 1] / o[..., 2]
    o2 = 1.0 + 2.0 * near / o[..., 2]
    d0 = ax * (directions[..., 0] / directions[..., 2] - o[..., 0] / o[..., 2])
    d1 = ay * (directions[..., 1] / directions[..., 2] - o[..., 1] / o[..., 2])
    d2 = -2.0 * near / o[..., 2]
    return torch.stack([o0, o1, o2], -1), torch.stack([d0, d1, d2], -1)


def ray_orientation(directions: Tensor, up: Tensor, orthonormal: bool = False) -> Tensor:
    """The paper's 6-D view code (official ``rot_utils.dirup_to_rotmat``).

    Builds the frame (up′, dir, side) with dir = d/‖d‖, u = up/‖up‖, side = u × dir,
    up′ = dir × side, stacks them as the *rows* of R, and returns the first two rows of Rᵀ
    flattened: (up′ₓ, dirₓ, sideₓ, up′ᵧ, dirᵧ, sideᵧ). As in the official code ``side`` is not
    renormalised, so its length is sin∠(up, dir) (exactly 1 only when up ⊥ dir). The code encodes
    the direction *and* the camera roll. Use world-space directions (pre-NDC for LLFF) and the
    camera's up axis ``c2w[:3, 1]``. ``orthonormal=True`` renormalises side (and so up′) to
    give an exact rotation.

    Args:
        directions: Tensor  # [..., 3] (any length)
        up: Tensor  # [..., 3] camera up vectors, broadcast against directions
    Returns:
        Tensor  # [..., 6]

    Example::

        ray_orientation(torch.tensor([[0., 0, -1]]), torch.tensor([[0., 1, 0]]))
        # tensor([[0., 0., -1., 1., 0., 0.]])
    """
    d = directions / directions.norm(dim=-1, keepdim=True)
    u = up / up.norm(dim=-1, keepdim=True)
    u, d = torch.broadcast_tensors(u, d)
    side = torch.cross(u, d, dim=-1)
    if orthonormal:
        side = side / side.norm(dim=-1, keepdim=True)
    up2 = torch.cross(d, side, dim=-1)
    rot = torch.stack([up2, d, side], dim=-2)  # rows
    return rot.transpose(-1, -2).reshape(*rot.shape[:-2], 9)[..., :6]
