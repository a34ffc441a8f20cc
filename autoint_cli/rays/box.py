"""Ray–box intersection: clip each ray's [near, far] to an axis-aligned box (slab method).

A ray that misses the box gets the empty interval near = far; `autoint_cli.render.aabb`
then renders only the rays with far > near.
"""

from __future__ import annotations

import torch
from torch import Tensor


def ray_box(
    origins: Tensor, directions: Tensor, box: Tensor, near: Tensor, far: Tensor
) -> tuple[Tensor, Tensor]:
    """Slab intersection of rays ``o + t·d``, t ∈ [near, far], with an axis-aligned box.

    origins, directions: Tensor  # [n_rays, 3] (directions need not be unit, t is in units of |d|)
    box: Tensor  # [2, 3] (min corner, max corner)
    near, far: Tensor  # [n_rays]
    Returns (near', far') [n_rays]: the part of [near, far] inside the box (closed slabs, so a
    ray along a face counts as inside). A ray starting inside the box keeps its near; a miss
    (or a box behind the ray or outside [near, far]) gets near' = far' = near, an empty interval.
    A zero direction component is a ray parallel to that slab: inside it for every t, or never.

    Example::

        >>> box = torch.tensor([[-1.0, -1, -1], [1, 1, 1]])
        >>> ray_box(torch.tensor([[-3.0, 0, 0]]), torch.tensor([[1.0, 0, 0]]), box,
        ...         torch.tensor([0.0]), torch.tensor([10.0]))
        (tensor([2.]), tensor([4.]))
    """
    lo, hi = box[0].to(origins), box[1].to(origins)
    parallel = directions == 0
    inv = 1.0 / torch.where(parallel, torch.ones_like(directions), directions)
    t0, t1 = (lo - origins) * inv, (hi - origins) * inv
    t_min, t_max = torch.minimum(t0, t1), torch.maximum(t0, t1)
    # Parallel slabs: no constraint if the origin lies between the planes, else never inside.
    inside = (origins >= lo) & (origins <= hi)
    inf = torch.full_like(t_min, float("inf"))
    t_min = torch.where(parallel, torch.where(inside, -inf, inf), t_min)
    t_max = torch.where(parallel, torch.where(inside, inf, -inf), t_max)
    enter = torch.maximum(t_min.amax(-1), near)
    leave = torch.minimum(t_max.amin(-1), far)
    hit = leave > enter
    return torch.where(hit, enter, near), torch.where(hit, leave, near)
