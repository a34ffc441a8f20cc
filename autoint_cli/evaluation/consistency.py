"""How far AutoInt's training render is from its test-time render.

Training composites the grad network sampled inside sections (relu/sigmoid per section mean);
rendering composites ΔΦ between the posts (relu of ΔΦσ). Where ∂Φσ/∂t changes sign inside a
section the two disagree. `consistency` measures both symptoms on the same rays: the fraction
of sections with ΔΦσ < 0 and the PSNR of the grad-mode render against the integral render.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch

from ..metrics.quality import psnr_from_mse
from ..rays import Rays
from ..render.aabb import render_hits
from ..render.field import FieldRenderOptions, RadianceField


@torch.no_grad()
def consistency(
    model: RadianceField,
    rays: Rays | Iterable[Rays],
    background,
    chunk: int,
    n_sections: int | None = None,
) -> dict:
    """Grad-mode against integral-mode render of ``rays`` at ``n_sections`` (None: trained N).

    rays: Rays  # [n_rays], or an iterable of them (e.g. one per view), pooled
    background: [3], a scalar or None (black)
    The grad render takes the K samples of each section at their stratum midpoints (no jitter)
    and the integral render runs without early termination, so every section is counted.
    Returns {"negative_fraction": sections with ΔΦσ < 0 ÷ sections of rays with far > near,
    "grad_integral_psnr": PSNR (dB) of the grad render against the integral render (peak 1),
    "negative_sections", "sections", "rays"}.
    """
    n = n_sections or model.cfg.n_sections
    negatives, sections, squared, count = 0, 0, 0.0, 0
    for batch in [rays] if isinstance(rays, Rays) else rays:
        for i in range(0, len(batch), chunk):
            part = batch[i : i + chunk]
            integral = model.render_integral(part, background, FieldRenderOptions(n_sections))
            grad = render_hits(
                model.render_grad, part, background, None, False, n_sections=n_sections
            )
            negatives += int(integral["negative_sections"])
            sections += int((part.far > part.near).sum()) * n
            squared += float((grad["rgb"] - integral["rgb"]).pow(2).sum())
            count += len(part)
    return {
        "negative_fraction": negatives / max(sections, 1),
        "grad_integral_psnr": psnr_from_mse(squared / max(3 * count, 1)),
        "negative_sections": negatives,
        "sections": sections,
        "rays": count,
    }


def run_consistency(run, split: str, every: int, device: torch.device) -> dict | None:
    """`consistency` over every ``every``-th view of ``split`` of a loaded run (`runs.Run`),
    pooled over the views; None for models without an integral render (NeRF)."""
    if not isinstance(run.model, RadianceField):
        return None
    views = range(0, run.source.num_views(split), every)
    rays = (run.source.view_rays(split, i).to(device) for i in views)  # one view at a time
    bg = run.source.background
    report = consistency(
        run.model, rays, None if bg is None else bg.to(device), run.cfg.render.chunk
    )
    return {"split": split, "views": len(views), "step": run.step, **report}
