"""Spend network evaluations only inside the scene's axis-aligned bounding box.

`ray_box` clips ray intervals to a box (slab method); a ray that misses it gets an empty
interval ``far ≤ near``. `render_hits` then runs a model's render on the rays with a non-empty
interval only and gives every other ray the background colour at zero cost.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from .compositing import add_background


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


def render_hits(
    render: Callable[..., dict[str, Tensor]], rays, background, *args, **kwargs
) -> dict[str, Tensor]:
    """``render(rays[hit], background, *args, **kwargs)`` for the rays with ``far > near`` only.

    ``background``: a colour [3], a scalar or None (black). Per-ray outputs (tensors whose
    first axis is the hit count) are scattered back to all rays: misses get 0, and for ``rgb*``
    keys the background colour (what an empty ray renders). Scalars pass through, except
    ``evals_per_ray_actual`` (the model's mean over its rays), rescaled to the mean over all
    rays with misses counting 0. Differentiable (training uses it too).
    """
    # The one device→host wait of a call: the hit count sizes what follows (no static-shape
    # alternative renders fewer rays). len(idx) is then known without a second wait.
    idx = (rays.far > rays.near).nonzero().squeeze(-1)
    n, n_hit = len(rays), len(idx)
    if n_hit == n:
        return render(rays, background, *args, **kwargs)
    out = render(rays[idx], background, *args, **kwargs)
    full: dict[str, Tensor] = {}
    for key, value in out.items():
        if key == "evals_per_ray_actual":
            full[key] = value * (n_hit / n) if n_hit else torch.zeros_like(value)
        elif torch.is_tensor(value) and value.dim() >= 1 and value.shape[0] == n_hit:
            fill = value.new_zeros(n, *value.shape[1:])
            if key.startswith("rgb"):  # a miss: all light reaches the background
                fill = add_background(fill, value.new_ones(n), background)
            full[key] = fill.index_put((idx,), value)
        else:
            full[key] = value
    return full
