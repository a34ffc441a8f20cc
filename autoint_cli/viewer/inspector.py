"""The ray inspector: for one ray, the density along t against where the sections fall.

AutoInt renders a ray from its integral network Φ at N + 1 posts; a section's optical depth is
ΔΦσ across it. The inspector samples the grad network's σ (∂Φσ/∂t, what training fits) densely
along the ray and sets beside it the posts and each section's weight, for the posts the run
places (its sampler) and for uniform posts at the same N: where the sections fall against
where the scene is. It needs a model with sections, posts and its Φ (`probes`): AutoInt's
radiance field; other models get None.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
import torch

from ..rays import Rays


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
    """Whether `probe_ray` can inspect ``model`` (AutoInt's field: posts, Φ and its grad)."""
    return all(hasattr(model, a) for a in ("posts", "_phi", "_evaluate", "_inputs", "_density"))


@torch.no_grad()
def probe_ray(
    model: torch.nn.Module, ray: Rays, n_sections: int, use_sampler: bool, samples: int = 256
) -> RayProbe | None:
    """The `RayProbe` of ``ray`` (a batch of one) at N = ``n_sections``; None where the model
    cannot be probed or the ray misses the scene (near ≥ far).

    Example::

        probe = probe_ray(run.model, camera_rays(run.source, pose, k)[2080:2081], 8, True)
        probe.posts.shape, probe.weights.sum()  # (9,), 0.98
    """
    if not probes(model) or not float(ray.far[0]) > float(ray.near[0]):
        return None
    device = next(model.parameters()).device
    ray = ray.to(device)
    t = torch.linspace(float(ray.near[0]), float(ray.far[0]), samples, device=device)[None]
    with torch.enable_grad():  # the grad network is Φ's derivative in t
        sigma = model._evaluate(model._inputs(ray, t), grad=True)[..., 0]
    sigma = model._density(sigma.detach())
    posts = model.posts(ray, n_sections, use_sampler)
    sampler = bool(use_sampler and not torch.allclose(posts, _uniform(ray, n_sections)))
    uniform = _uniform(ray, n_sections)
    return RayProbe(
        t[0].cpu().numpy(),
        sigma[0].float().cpu().numpy(),
        posts[0].float().cpu().numpy(),
        _weights(model, ray, posts)[0].cpu().numpy(),
        uniform[0].float().cpu().numpy(),
        _weights(model, ray, uniform)[0].cpu().numpy(),
        sampler,
    )


def _uniform(ray: Rays, n: int) -> torch.Tensor:
    """Uniform posts [1, n + 1] from near to far."""
    u = torch.linspace(0.0, 1.0, n + 1, device=ray.near.device)
    return ray.near[:, None] + (ray.far - ray.near)[:, None] * u


def _weights(model, ray: Rays, posts: torch.Tensor) -> torch.Tensor:
    """Section weights [1, N] of the integral render at ``posts`` [1, N+1]: T·(1 − e^−τ) with
    τ = ΔΦσ (relu-clamped; softplus fields: softplus(ΔΦσ/δ)·δ, as the renderer)."""
    phi = model._phi(ray, posts, None)[..., 0].double()
    dphi, delta = phi[:, 1:] - phi[:, :-1], (posts[:, 1:] - posts[:, :-1]).double()
    if getattr(model.cfg, "density_activation", "relu") == "relu":
        tau = torch.relu(dphi)
    else:
        tau = torch.nn.functional.softplus(dphi / delta.clamp_min(1e-10)) * delta
    alive = torch.exp(-torch.cumsum(tau, -1))
    before = torch.cat([torch.ones_like(alive[:, :1]), alive[:, :-1]], -1)
    return (before * (1 - torch.exp(-tau))).float()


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
