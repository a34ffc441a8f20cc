"""The ray inspector: for one ray, the density along t against where the sections fall.

AutoInt renders a ray from its integral network Φ at N + 1 posts; a section's optical depth is
ΔΦσ across it. The inspector samples the grad network's σ (∂Φσ/∂t, what training fits) densely
along the ray and sets beside it the posts and each section's weight, for the posts the run
places (its sampler) and for uniform posts at the same N: where the sections fall against
where the scene is. It needs a model with posts, the grad network's density along a ray and
section weights (`probes`): AutoInt's radiance field; other models get None.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
import torch

from ..rays import Rays
from ..render.sampling import uniform_posts


@dataclass
class RayProbe:
    """One ray's density and sections (t in the ray's units, ``near`` … ``far``)."""

    t: np.ndarray  # [S] dense samples along the ray
    sigma: np.ndarray  # [S] the grad network's density at t (after the density activation)
    posts: np.ndarray  # [N+1] the posts the render uses
    weights: np.ndarray  # [N] each section's weight in that render
    uniform_posts: np.ndarray  # [N+1] uniform posts at the same N
    uniform_weights: np.ndarray  # [N] their weights
    sampler: bool  # whether a learned sampler placed ``posts``


def probes(model: torch.nn.Module) -> bool:
    """Whether `probe_ray` can inspect ``model`` (AutoInt's field: its posts, the grad
    network's density along a ray and the integral render's section weights)."""
    return all(hasattr(model, a) for a in ("posts", "density_along", "section_weights"))


@torch.no_grad()
def probe_ray(
    model: torch.nn.Module,
    ray: Rays,
    n_sections: int,
    use_sampler: bool,
    samples: int = 256,
    sampler=None,
) -> RayProbe | None:
    """The `RayProbe` of ``ray`` (a batch of one) at N = ``n_sections``; None where the model
    cannot be probed or the ray misses the scene (near ≥ far). ``sampler``: a `Sampler` that
    places the posts instead of the run's (the viewer's untrained choices).

    Example::

        probe = probe_ray(run.model, camera_rays(run.source, pose, k)[2080:2081], 8, True)
        probe.posts.shape, probe.weights.sum()  # (9,), 0.98
    """
    if not probes(model) or not float(ray.far[0]) > float(ray.near[0]):
        return None
    device = next(model.parameters()).device
    ray = ray.to(device)
    t = torch.linspace(float(ray.near[0]), float(ray.far[0]), samples, device=device)[None]
    posts = model.posts(ray, n_sections, use_sampler, sampler)
    uniform = uniform_posts(ray.near, ray.far, n_sections)
    return RayProbe(
        t[0].cpu().numpy(),
        model.density_along(ray, t)[0].float().cpu().numpy(),
        posts[0].float().cpu().numpy(),
        model.section_weights(ray, posts)[0].cpu().numpy(),
        uniform[0].float().cpu().numpy(),
        model.section_weights(ray, uniform)[0].cpu().numpy(),
        bool(use_sampler and not torch.allclose(posts, uniform)),
    )


def plot_probe(probe: RayProbe, width: int = 480, height: int = 300) -> np.ndarray:
    """The probe as a chart [height, width, 3] uint8: σ along t, the posts as vertical lines
    and the sections' weights as bars, the run's posts above and uniform posts below."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width / 100, height / 100), dpi=100)
    rows = (
        (probe.posts, probe.weights, "sampler posts" if probe.sampler else "posts"),
        (probe.uniform_posts, probe.uniform_weights, "uniform posts"),
    )
    for row, (posts, weights, label) in enumerate(rows):
        ax = fig.add_subplot(2, 1, row + 1)
        ax.plot(probe.t, probe.sigma, color="black", lw=1)
        ax.set_ylabel("σ", fontsize=8)
        for p in posts:
            ax.axvline(p, color="tab:blue", lw=0.6, alpha=0.7)
        twin = ax.twinx()
        twin.bar(posts[:-1], weights, np.diff(posts), align="edge", color="tab:orange", alpha=0.4)
        twin.set_ylim(0, 1)
        twin.set_ylabel("weight", fontsize=8)
        ax.set_title(f"{label}: Σ weight {weights.sum():.2f}", fontsize=8)
        ax.tick_params(labelsize=7)
        twin.tick_params(labelsize=7)
    fig.axes[0].set_xlabel("")
    fig.axes[-2].set_xlabel("t", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="raw", dpi=100)
    w, h = fig.canvas.get_width_height()
    return np.frombuffer(buf.getvalue(), np.uint8).reshape(h, w, 4)[..., :3].copy()
