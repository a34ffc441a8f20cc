"""Spend network evaluations only inside the scene's axis-aligned bounding box.

`autoint_cli.rays.ray_box` clips ray intervals to a box (slab method); a ray that misses it
gets an empty interval ``far ≤ near``. `render_hits` then runs a model's render on the rays
with a non-empty interval only and gives every other ray the background colour at zero cost.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from .compositing import add_background, background_rows


def render_hits(
    render: Callable[..., dict[str, Tensor]], rays, background, *args, **kwargs
) -> dict[str, Tensor]:
    """``render(rays[hit], background, *args, **kwargs)`` for the rays with ``far > near`` only.

    ``background``: a colour [3] or one per ray [n_rays, 3], a scalar or None (black). Per-ray
    outputs (tensors whose first axis is the hit count) are scattered back to all rays: misses
    get 0, and for ``rgb*`` keys the background colour (what an empty ray renders). Scalars
    pass through, except ``evals_per_ray_actual`` (the model's mean over its rays), rescaled to
    the mean over all rays with misses counting 0. Differentiable (training uses it too).
    """
    # The one device→host wait of a call: the hit count sizes what follows (no static-shape
    # alternative renders fewer rays). len(idx) is then known without a second wait.
    idx = (rays.far > rays.near).nonzero().squeeze(-1)
    n, n_hit = len(rays), len(idx)
    if n_hit == n:
        return render(rays, background, *args, **kwargs)
    out = render(rays[idx], background_rows(background, idx), *args, **kwargs)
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
