"""The built-in procedural scene: analytic density and colour fields and a reference volume
renderer. Cameras and the writers for the Blender, LLFF and DeepVoxels formats are in
:mod:`autoint_cli.data.builtin`.

The scene is a few coloured primitives inside the cube [−1.3, 1.3]³ (density is exactly 0
outside it): two near-opaque solids (a sphere and a rounded box, smooth 0.02-wide edges), a
soft blob (a compact C² bump) that is opaque at its core and translucent at its rim, and a
translucent sphere. σ(x) ≥ 0 is the sum of the primitives' densities (per world unit);
c(x) ∈ [0, 1]³ is their density-weighted mean colour, each with a linear colour gradient.

Rendering is the emission–absorption integral ``C = ∫ T(s) σ(s) c(s) ds + T(∞)·bg`` over metric
distance s, by midpoint quadrature with many samples inside the ray's intersection with the
primitives' support (empty space is skipped). It is deliberately a small
self-contained reference (no engine import); :meth:`ProceduralScene.optical_depth` gives dense
ground-truth ∫σ ds for numerical tests.

Every function takes torch tensors (any float dtype, computed in that dtype); the fields also
accept numpy arrays and then return numpy.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from .scene import Intrinsics

#: NeRF-synthetic's horizontal field of view (lego), used by default for the built-in cameras.
CAMERA_ANGLE_X = 0.6911112070083618
BOX_RADIUS = 1.3


@dataclass(frozen=True)
class Primitive:
    """One shape. ``size``: sphere radius, box half-extents (rounded by ``round``), blob
    support radius R."""

    kind: str  # 'sphere', 'box' or 'blob'
    center: tuple[float, float, float]
    size: float | tuple[float, float, float]
    sigma: float  # peak density per world unit
    color: tuple[float, float, float]
    tint: tuple[float, float, float] = (0.0, 0.0, 0.0)  # colour change per unit along x, y, z
    round: float = 0.0


DEFAULT_PRIMITIVES = (
    # near-opaque red sphere (optical depth ≈ 50 through its centre)
    Primitive("sphere", (-0.45, 0.25, 0.10), 0.42, 60.0, (0.85, 0.25, 0.15), (0.3, 0.2, 0.0)),
    # near-opaque green rounded box
    Primitive(
        "box", (0.45, 0.30, -0.20), (0.28, 0.22, 0.30), 40.0, (0.2, 0.7, 0.3), (0, 0.3, 0.3), 0.05
    ),
    # blue soft blob σ(1 − r²/R²)³: optical depth (32/35)·σR ≈ 2.5 through the core, soft rim
    Primitive("blob", (0.25, -0.40, 0.35), 0.55, 5.0, (0.2, 0.4, 0.9), (0.0, 0.2, -0.3)),
    # translucent yellow sphere (optical depth ≈ 1 through its centre)
    Primitive("sphere", (-0.30, -0.45, -0.40), 0.35, 1.5, (0.95, 0.85, 0.2), (0.0, -0.3, 0.2)),
)


@contextmanager
def single_thread():
    """Run torch CPU ops on one thread. The renderer's tensors are small (~10⁵ elements), where
    intra-op threads gain little and, on a shared machine, thread contention made rendering
    ~30× slower (measured: 2 threads under load 0.1 s vs 1 thread 0.003 s for one gather)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def _torch_fn(fn):
    """Let a field take numpy (returning numpy) as well as torch."""

    def wrapper(self, x):
        if isinstance(x, Tensor):
            return fn(self, x)
        out = fn(self, torch.as_tensor(np.asarray(x, dtype=np.float64)))
        return tuple(o.numpy() for o in out) if isinstance(out, tuple) else out.numpy()

    wrapper.__doc__ = fn.__doc__
    wrapper.__name__ = fn.__name__
    return wrapper


@dataclass(frozen=True)
class ProceduralScene:
    """Analytic fields and reference rendering of the built-in scene."""

    primitives: tuple[Primitive, ...] = DEFAULT_PRIMITIVES
    box_radius: float = BOX_RADIUS
    edge: float = 0.02  # width of the solids' smooth density edge
    bounding_box: np.ndarray = field(
        default_factory=lambda: np.array([[-BOX_RADIUS] * 3, [BOX_RADIUS] * 3], np.float32)
    )

    def support_radius(self, p: Primitive) -> float:
        """Radius of the ball around ``p.center`` outside which ``p``'s density is exactly 0.

        Solids are cut where their smooth edge has decayed to σ·e⁻¹⁵ (< 2e-5 here), blobs have
        compact support by construction; the renderer skips everything outside these balls.
        """
        if p.kind == "blob":
            return float(p.size)
        extent = float(np.linalg.norm(np.broadcast_to(np.asarray(p.size, float), 3)))
        return (extent if p.kind == "box" else float(p.size)) + 15.0 * self.edge

    def _one(self, p: Primitive, d: Tensor, r: Tensor) -> Tensor:
        """Density of ``p`` at offsets ``d = x − centre`` [m, 3] with ``r = ‖d‖`` [m], for
        points inside its support ball."""
        if p.kind == "sphere":
            return p.sigma * torch.sigmoid((p.size - r) / self.edge)
        if p.kind == "box":
            q = d.abs() - d.new_tensor(p.size) + p.round
            sdf = q.clamp_min(0).norm(dim=-1) + q.amax(-1).clamp_max(0) - p.round
            return p.sigma * torch.sigmoid(-sdf / self.edge)
        if p.kind == "blob":
            # smooth (C²) bump σ·(1 − r²/R²)³ on r < R: soft edges, exactly 0 beyond R
            return p.sigma * (1.0 - (r / p.size) ** 2).clamp_min(0) ** 3
        raise ValueError(f"unknown primitive kind {p.kind!r}")

    def _add(self, p: Primitive, d: Tensor, idx: Tensor, sigma: Tensor, weighted: Tensor):
        """Accumulate ``p``'s density and density-weighted colour at offsets ``d`` [m, 3] from
        its centre into the flat buffers at ``idx`` [m]."""
        s = self._one(p, d, d.norm(dim=-1))
        col = (d.new_tensor(p.color) + d.new_tensor(p.tint) * d).clamp(0, 1)
        sigma.index_add_(0, idx, s)
        weighted.index_add_(0, idx, s[:, None] * col)

    def _fields(self, x: Tensor) -> tuple[Tensor, Tensor]:
        shape, x = x.shape[:-1], x.reshape(-1, 3)
        sigma = x.new_zeros(len(x))
        weighted = x.new_zeros(x.shape)
        for p in self.primitives:
            # evaluate each primitive only inside its support ball
            d = x - x.new_tensor(p.center)
            idx = torch.nonzero((d * d).sum(-1) < self.support_radius(p) ** 2).squeeze(-1)
            if idx.numel():
                self._add(p, d[idx], idx, sigma, weighted)
        color = (weighted / sigma.clamp_min(1e-12)[:, None]).clamp(0, 1)
        inside = (x.abs() <= self.box_radius).all(-1)
        sigma = torch.where(inside, sigma, torch.zeros_like(sigma))
        return sigma.reshape(shape), color.reshape(*shape, 3)

    def _fields_on_rays(self, o, d, t, chords) -> tuple[Tensor, Tensor]:
        """Fields at ``o + t·d`` (t: [r, n], inside the box) using each primitive's chord
        (lo, hi) [r] to find the samples inside its support without any 3-D distance test."""
        r, n = t.shape
        sigma = t.new_zeros(r * n)
        weighted = t.new_zeros(r * n, 3)
        for p, (lo, hi) in zip(self.primitives, chords, strict=True):
            ri, si = torch.nonzero((t > lo[:, None]) & (t < hi[:, None]), as_tuple=True)
            if ri.numel():
                x = o[ri] + t[ri, si, None] * d[ri] - t.new_tensor(p.center)
                self._add(p, x, ri * n + si, sigma, weighted)
        color = (weighted / sigma.clamp_min(1e-12)[:, None]).clamp(0, 1)
        return sigma.reshape(r, n), color.reshape(r, n, 3)

    @_torch_fn
    def density(self, x: Tensor) -> Tensor:
        """σ(x) ≥ 0 per world unit. ``x: [..., 3] → [...]``."""
        return self._fields(x)[0]

    @_torch_fn
    def color(self, x: Tensor) -> Tensor:
        """c(x) ∈ [0, 1]³. ``x: [..., 3] → [..., 3]``."""
        return self._fields(x)[1]

    @_torch_fn
    def fields(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """(σ(x), c(x)) in one pass. ``x: [..., 3] → ([...], [..., 3])``."""
        return self._fields(x)

    def clip_to_box(self, origins: Tensor, directions: Tensor, near, far):
        """Ray-parameter interval [t0, t1] of each ray where the density can be non-zero: the
        span of its intersections with the primitives' support balls, clipped to the box and to
        [near, far] (t is the parameter of the given, possibly unnormalised, d).

        origins, directions: [n, 3]; near, far: scalars or [n] → t0, t1: [n] (t1 ≤ t0: miss).
        """
        return self._clip(origins, directions, near, far)[:2]

    def _clip(self, origins, directions, near, far):
        r = self.box_radius
        safe = torch.where(directions.abs() < 1e-12, torch.full_like(directions, 1e-12), directions)
        ta, tb = (-r - origins) / safe, (r - origins) / safe
        t0 = torch.minimum(ta, tb).amax(-1)
        t1 = torch.maximum(ta, tb).amin(-1)
        dd = (directions * directions).sum(-1)
        lo = torch.full_like(t0, math.inf)
        hi = torch.full_like(t0, -math.inf)
        chords = []
        for p in self.primitives:
            # |o + t d − c|² = R²  →  t = (−b ± √(b² − dd·(|oc|² − R²))) / dd
            oc = origins - origins.new_tensor(p.center)
            b = (oc * directions).sum(-1)
            disc = b * b - dd * ((oc * oc).sum(-1) - self.support_radius(p) ** 2)
            root = disc.clamp_min(0).sqrt()
            hit = disc > 0
            a_p = torch.where(hit, (-b - root) / dd, math.inf)
            b_p = torch.where(hit, (-b + root) / dd, -math.inf)
            chords.append((a_p, b_p))
            lo, hi = torch.minimum(lo, a_p), torch.maximum(hi, b_p)
        near = torch.as_tensor(near, dtype=origins.dtype, device=origins.device)
        far = torch.as_tensor(far, dtype=origins.dtype, device=origins.device)
        lo = torch.maximum(torch.maximum(t0, lo), near)
        hi = torch.minimum(torch.minimum(t1, hi), far)
        return lo, hi, chords

    def optical_depth(self, origins, directions, t0, t1, n: int = 4096, chunk: int = 256):
        """Ground-truth ∫σ ds along ``o + t·d`` for t ∈ [t0, t1] (metric: includes ‖d‖), by
        dense midpoint quadrature over the part of the interval inside the box.

        Args:
            origins, directions: Tensor  # [n_rays, 3]
            t0, t1: float | Tensor  # scalars or [n_rays]
        Returns:
            Tensor  # [n_rays] optical depth τ; transmittance is exp(−τ)

        Example::

            scene.optical_depth(torch.tensor([[0., 0, 4]]), torch.tensor([[0., 0, -1]]), 0., 8.)
        """
        with single_thread():
            return self._optical_depth(origins, directions, t0, t1, n, chunk)

    def _optical_depth(self, origins, directions, t0, t1, n, chunk):
        a, b = self.clip_to_box(origins, directions, t0, t1)
        out = []
        for s in range(0, len(origins), chunk):
            o, d = origins[s : s + chunk], directions[s : s + chunk]
            lo, hi = a[s : s + chunk], b[s : s + chunk]
            length = (hi - lo).clamp_min(0)
            u = (torch.arange(n, dtype=o.dtype, device=o.device) + 0.5) / n
            t = lo[:, None] + u * length[:, None]
            sigma = self.density(o[:, None] + t[..., None] * d[:, None])
            out.append(sigma.sum(-1) * length / n * d.norm(dim=-1))
        return torch.cat(out)

    def transmittance(self, origins, directions, t0, t1, n: int = 4096) -> Tensor:
        """exp(−optical_depth): the fraction of light crossing [t0, t1]. Shape [n_rays]."""
        return torch.exp(-self.optical_depth(origins, directions, t0, t1, n))

    def render_rays(
        self,
        origins: Tensor,
        directions: Tensor,
        near=0.0,
        far=math.inf,
        n_samples: int = 256,
        background: float = 1.0,
        chunk: int = 4096,
    ) -> dict[str, Tensor]:
        """Reference volume rendering of rays (midpoint quadrature, exact per-segment alpha).

        Args:
            origins, directions: Tensor  # [n_rays, 3]; t is the parameter of d as given
            near, far: float | Tensor  # ray-parameter bounds, scalars or [n_rays]
            background: grey level composited behind the volume
        Returns:
            rgb: Tensor  # [n_rays, 3] composited on ``background``
            opacity: Tensor  # [n_rays] 1 − T(far)
            depth: Tensor  # [n_rays] expected t (0 where the ray sees nothing)

        Example::

            o, d = camera_rays(k, c2w)
            out = scene.render_rays(o.reshape(-1, 3), d.reshape(-1, 3), 2.0, 6.0)
        """
        with single_thread():
            return self._render_rays(origins, directions, near, far, n_samples, background, chunk)

    def _render_rays(self, origins, directions, near, far, n_samples, background, chunk):
        t0, t1, chords = self._clip(origins, directions, near, far)
        n = len(origins)
        rgb = origins.new_full((n, 3), float(background))
        opacity = origins.new_zeros(n)
        depth = origins.new_zeros(n)
        active = torch.nonzero(t1 > t0).squeeze(-1)  # rays that miss every primitive: background
        u = (torch.arange(n_samples, dtype=origins.dtype, device=origins.device) + 0.5) / n_samples
        for s in range(0, len(active), chunk):
            idx = active[s : s + chunk]
            o, d, lo, hi = origins[idx], directions[idx], t0[idx], t1[idx]
            length = hi - lo
            t = lo[:, None] + u * length[:, None]  # [r, n]
            sigma, color = self._fields_on_rays(o, d, t, [(a[idx], b[idx]) for a, b in chords])
            tau = sigma * (length / n_samples * d.norm(dim=-1))[:, None]  # σ·δ, metric
            alpha = 1.0 - torch.exp(-tau)
            trans = torch.exp(-(torch.cumsum(tau, -1) - tau))  # exclusive: T before each segment
            w = trans * alpha
            acc = w.sum(-1)
            rgb[idx] = (w[..., None] * color).sum(-2) + (1 - acc[:, None]) * background
            opacity[idx] = acc
            depth[idx] = (w * t).sum(-1)
        return {"rgb": rgb, "opacity": opacity, "depth": depth}

    def render_view(
        self, intrinsics: Intrinsics, c2w, near=0.0, far=math.inf, n_samples: int = 256
    ) -> tuple[np.ndarray, np.ndarray]:
        """Render one camera: (premultiplied rgb [H, W, 3], alpha [H, W]) as float32 numpy.
        Composite on a background ``bg`` with ``rgb + (1 − alpha)·bg``."""
        h, w = intrinsics.height, intrinsics.width
        o, d = camera_rays(intrinsics, torch.as_tensor(np.asarray(c2w), dtype=torch.float32))
        out = self.render_rays(o.reshape(-1, 3), d.reshape(-1, 3), near, far, n_samples, 0.0)
        rgb = out["rgb"].reshape(h, w, 3).clamp(0, 1).numpy().astype(np.float32)
        return rgb, out["opacity"].reshape(h, w).clamp(0, 1).numpy().astype(np.float32)


def camera_rays(k: Intrinsics, c2w: Tensor) -> tuple[Tensor, Tensor]:
    """Rays through every pixel centre of a pinhole camera, in the convention of
    `autoint_cli.rays.pixel_rays` (which the tests check this against, bit for bit). Computed
    here so that the datasets, below the rays layer, import nothing of it.

    Args:
        c2w: Tensor  # [4, 4] camera-to-world, OpenGL axes
    Returns:
        origins, directions: Tensor  # [H, W, 3], directions with camera-frame z = −1
    """
    rows, cols = torch.meshgrid(
        torch.arange(k.height, dtype=c2w.dtype), torch.arange(k.width, dtype=c2w.dtype),
        indexing="ij",
    )  # fmt: skip
    fx, fy, cx, cy = torch.tensor([k.focal_x, k.focal_y, k.cx, k.cy], dtype=c2w.dtype).unbind()
    x = (cols + 0.5 - cx) / fx
    y = -(rows + 0.5 - cy) / fy
    dirs = torch.stack([x, y, -torch.ones_like(x)], -1)
    directions = torch.einsum("...ij,...j->...i", c2w[:3, :3], dirs)
    return c2w[:3, 3].expand(directions.shape), directions
