"""Multivariable integration (supplement §1, Eq. 1–7): mixed partials and box integrals.

For each target f on [−1, 1]ⁿ (n = 2 or 3) the grad network ∂ⁿΦ/∂x₁…∂xₙ is fitted to f; the
integral of f over any box [a, b] is then read off the integral network Φ at the 2ⁿ corners
(Eq. 5 for n = 2, Eq. 7 for n = 3). Targets:

- ``gauss2d`` / ``gauss3d``: a seeded mixture of isotropic Gaussians; box integrals in closed
  form (products of erf differences);
- ``image2d``: ``skimage.data.camera`` resized to ``image_size``², read as a piecewise-constant
  function on the pixel cells; box integrals exact through per-axis cell-overlap weights (a
  summed-area computation with fractional pixels).

Monte Carlo comparison: MC averages f at uniform points in the box and is given the *exact* f
(its best case: no fitting error), with N = 1, 2, 4, … samples per box. Its error follows
c/√N; N_eq = (c / AutoInt error)² is the number of samples MC needs to match AutoInt. Each MC
sample is timed at the cost of one grad-network evaluation (the representation a learned field
offers), against AutoInt's 2ⁿ evaluations of Φ per box; the ratio is the speed-up at equal error.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Literal

import numpy as np
import torch

from ..config import ConfigValueError
from ..engine import IntegralNetwork, PositionalEncoding, Sequential, definite_integral, mlp
from ..fileio import save_figure
from .common import ReportStep, Table, adam_cosine, e, positive, pyplot
from .integral_1d import Activation

TargetName = Literal["gauss2d", "image2d", "gauss3d"]


@dataclass
class NetConfig:
    width: int = 64  # hidden width of Φ
    layers: int = 4  # Linear layers of Φ
    bands: int = 4  # normalised positional-encoding bands per coordinate
    activation: Activation = "swish"  # activation of Φ

    def validate(self) -> None:
        positive(self, "width", "layers")
        if self.bands < 0:
            raise ConfigValueError("bands", f"must be >= 0, got {self.bands}")


@dataclass
class TrainConfig:
    steps: int = 600  # Adam steps per 2-D target fitting ∂²Φ/∂x∂y to f
    steps_3d: int = 400  # Adam steps per 3-D target (∂³Φ/∂x∂y∂z costs about 2× per point)
    batch: int = 1024  # uniformly drawn training points per step
    lr: float = 3e-3  # Adam learning rate (cosine-decayed to 1 % over the run)

    def validate(self) -> None:
        positive(self, "steps", "steps_3d", "batch", "lr")


@dataclass
class Config:
    targets: list[TargetName] = field(default_factory=lambda: ["gauss2d", "image2d", "gauss3d"])
    net: NetConfig = field(default_factory=NetConfig)  # integral network Φ
    train: TrainConfig = field(default_factory=TrainConfig)  # fitting the grad network
    gaussians: int = 5  # components of the Gaussian-mixture targets
    image_size: int = 32  # side of the downsampled camera image (pixels)
    boxes: int = 512  # random test boxes per target
    mc_max_log2: int = 12  # MC is run with N = 2^0 … 2^mc_max_log2 samples per box
    seed: int = 0  # seeds the targets, the networks and the data

    def validate(self) -> None:
        positive(self, "gaussians", "image_size", "boxes", "mc_max_log2")
        if not self.targets:
            raise ConfigValueError("targets", "needs at least one target")


# --- targets ---------------------------------------------------------------------------------


class GaussianMixture:
    """f(x) = Σ_k w_k exp(−|x − μ_k|² / 2s_k²) on [−1, 1]ⁿ; x [*, n] → [*]."""

    def __init__(self, dim: int, k: int, gen: torch.Generator):
        self.dim = dim
        self.mu = torch.rand(k, dim, generator=gen, dtype=torch.float64) * 1.4 - 0.7
        self.s = 0.15 + 0.25 * torch.rand(k, generator=gen, dtype=torch.float64)
        self.w = 0.5 + torch.rand(k, generator=gen, dtype=torch.float64)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        d2 = (x.double()[..., None, :] - self.mu).pow(2).sum(-1)  # [*, k]
        return (self.w * torch.exp(-d2 / (2 * self.s**2))).sum(-1)

    def box_integral(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """Exact ∫_[a,b] f: a, b [B, n] → [B]."""
        r = math.sqrt(2) * self.s[:, None]  # [k, 1]
        per_axis = (
            self.s[:, None]
            * math.sqrt(math.pi / 2)
            * (torch.erf((b[:, None] - self.mu) / r) - torch.erf((a[:, None] - self.mu) / r))
        )  # [B, k, n]
        return (self.w * per_axis.prod(-1)).sum(-1)


class PixelImage:
    """An image as a piecewise-constant function on [−1, 1]²: x (column), y (row) → pixel."""

    dim = 2

    def __init__(self, size: int):
        from skimage.data import camera
        from skimage.transform import resize

        img = resize(camera().astype(np.float64) / 255.0, (size, size), anti_aliasing=True)
        self.img = torch.from_numpy(img)  # [rows, cols]
        self.size = size
        self.edges = torch.linspace(-1, 1, size + 1, dtype=torch.float64)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        idx = ((x.double() + 1) / 2 * self.size).floor().long().clamp(0, self.size - 1)
        return self.img[idx[..., 1], idx[..., 0]]

    def _overlap(self, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
        """Length of [lo, hi] inside each pixel cell: [B] → [B, size]."""
        left, right = self.edges[:-1], self.edges[1:]
        return (torch.minimum(hi[:, None], right) - torch.maximum(lo[:, None], left)).clamp(min=0)

    def box_integral(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        wx, wy = self._overlap(a[:, 0], b[:, 0]), self._overlap(a[:, 1], b[:, 1])
        return torch.einsum("br,rc,bc->b", wy, self.img, wx)


def make_target(name: str, cfg: Config, gen: torch.Generator):
    if name == "image2d":
        return PixelImage(cfg.image_size)
    return GaussianMixture(2 if name == "gauss2d" else 3, cfg.gaussians, gen)


# --- fitting and evaluation ------------------------------------------------------------------


def build_network(dim: int, net: NetConfig) -> IntegralNetwork:
    pe = PositionalEncoding(dim, net.bands, normalize=True)
    body = Sequential(pe, mlp(pe.out_features, 1, net.width, net.layers, net.activation))
    return IntegralNetwork(body, in_features=dim)


def random_boxes(n: int, dim: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    u = torch.rand(2, n, dim, generator=gen, dtype=torch.float64) * 2 - 1
    return u.min(0).values, u.max(0).values


def box_errors(net, target, a, b) -> dict:
    dims = tuple(range(target.dim))
    with torch.no_grad():
        est = definite_integral(net, a.float(), b.float(), dims)[:, 0].double()
    true = target.box_integral(a, b)
    err = (est - true).abs()
    return {"mae": err.mean().item(), "relative": (err.mean() / true.abs().mean()).item()}


def monte_carlo(target, a, b, max_log2: int, gen: torch.Generator) -> tuple[list[int], list[float]]:
    """MC mean |error| over the boxes for N = 2^0 … 2^max_log2 samples of the exact f."""
    true = target.box_integral(a, b)
    vol = (b - a).prod(-1)
    ns, errs = [], []
    for k in range(max_log2 + 1):
        n = 2**k
        total = torch.zeros_like(true)
        for start in range(0, n, 1024):  # chunks bound the memory at boxes × 1024 points
            m = min(1024, n - start)
            u = torch.rand(a.shape[0], m, a.shape[1], generator=gen, dtype=torch.float64)
            total += target(a[:, None] + u * (b - a)[:, None]).sum(1)
        ns.append(n)
        errs.append((vol * total / n - true).abs().mean().item())
    return ns, errs


def seconds_per_call(fn, repeats: int = 3) -> float:
    fn()  # warm-up
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats


def run_target(name: str, cfg: Config, device, gen, progress, done: int, total: int) -> dict:
    target = make_target(name, cfg, gen)
    dim = target.dim
    dims = tuple(range(dim))
    steps = cfg.train.steps if dim == 2 else cfg.train.steps_3d
    net = build_network(dim, cfg.net)
    a, b = random_boxes(cfg.boxes, dim, gen)
    untrained = box_errors(net, target, a, b)
    net.to(device)
    opt, sched = adam_cosine(net.parameters(), cfg.train.lr, steps)
    start = time.perf_counter()
    for step in range(steps):
        x = torch.rand(cfg.train.batch, dim, generator=gen) * 2 - 1
        y = target(x).float()[:, None].to(device)
        loss = (net.grad(x.to(device), dims) - y).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        if progress is not None:
            progress(done + step + 1, total, f"{name} loss {loss.item():.2e}")
    train_seconds = time.perf_counter() - start
    net.cpu().eval()
    trained = box_errors(net, target, a, b)

    ns, mc_errs = monte_carlo(target, a, b, cfg.mc_max_log2, gen)
    # MC error ∝ N^-1/2: fit the constant on the measured curve, solve for AutoInt's error.
    c = float(np.median(np.array(mc_errs) * np.sqrt(ns)))
    n_eq = max(1, math.ceil((c / trained["mae"]) ** 2))
    reached = next((n for n, err in zip(ns, mc_errs) if err <= trained["mae"]), None)

    # Timing on the CPU copy (the evaluation device of this experiment), no autograd.
    af, bf = a.float(), b.float()
    with torch.no_grad():
        t_autoint = seconds_per_call(lambda: definite_integral(net, af, bf, dims))
        chunk = min(n_eq, max(1, 2**16 // cfg.boxes)) * cfg.boxes
        pts = torch.rand(chunk, dim, generator=gen) * 2 - 1
        t_chunk = seconds_per_call(lambda: net.grad(pts, dims))
    t_mc = t_chunk / chunk * n_eq * cfg.boxes  # linear in the number of network evaluations
    return {
        "dim": dim,
        "train_steps": steps,
        "train_seconds": train_seconds,
        "final_loss": loss.item(),
        "untrained": untrained,
        "trained": trained,
        "mean_abs_integral": target.box_integral(a, b).abs().mean().item(),
        "autoint_evaluations_per_box": 2**dim,
        "autoint_seconds": t_autoint,
        "mc_samples": ns,
        "mc_mae": mc_errs,
        "mc_samples_for_equal_error": n_eq,
        "mc_samples_reached_measured": reached,
        "mc_seconds_at_equal_error": t_mc,
        "speedup_at_equal_error": t_mc / t_autoint,
        "_net": net,
        "_target": target,
    }


def field_images(net, target, res: int = 96) -> dict:
    """f and the fitted ∂²Φ/∂x∂y on a grid (2-D targets), rows = y."""
    g = torch.linspace(-1, 1, res)
    yy, xx = torch.meshgrid(g, g, indexing="ij")
    x = torch.stack([xx, yy], -1)
    with torch.no_grad():
        fit = net.grad(x, (0, 1))[..., 0]
    return {"f": target(x).numpy(), "fit": fit.numpy()}


def run(cfg: Config, device: torch.device | None = None, progress: ReportStep = None) -> dict:
    device = device or torch.device("cpu")
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    total = sum(cfg.train.steps if t != "gauss3d" else cfg.train.steps_3d for t in cfg.targets)
    results, arrays, done = {}, {}, 0
    for name in cfg.targets:
        r = run_target(name, cfg, device, gen, progress, done, total)
        done += r["train_steps"]
        net, target = r.pop("_net"), r.pop("_target")
        if r["dim"] == 2:
            arrays[name] = field_images(net, target)
        results[name] = r
    return {"config": asdict(cfg), "targets": results, "arrays": arrays}


def tables(result: dict) -> list[Table]:
    header = ["target", "untrained", "AutoInt", "evals", "MC N", "t AutoInt", "t MC", "speed-up"]
    rows = []
    for name, r in result["targets"].items():
        rows.append(
            [
                name,
                e(r["untrained"]["relative"]),
                e(r["trained"]["relative"]),
                str(r["autoint_evaluations_per_box"]),
                f"{r['mc_samples_for_equal_error']:,}",
                f"{r['autoint_seconds'] * 1e3:.2f} ms",
                f"{r['mc_seconds_at_equal_error'] * 1e3:.1f} ms",
                f"{r['speedup_at_equal_error']:.0f}×",
            ]
        )
    boxes = result["config"]["boxes"]
    title = (
        f"Box integrals over {boxes} random boxes: relative error untrained / AutoInt (2ⁿ corner "
        "evaluations of Φ); MC N = samples of the exact f for equal error, timed as grad-network "
        "evaluations"
    )
    return [(title, header, rows)]


def plot(result: dict, path) -> None:
    from ..plot_style import plain_log_ticks  # imports matplotlib: heavy, for the figure only

    plt = pyplot()
    imgs = result["arrays"]
    n = 2 * len(imgs) + 1
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 3.4), layout="constrained")
    axes = np.atleast_1d(axes)
    i = 0
    for name, a in imgs.items():
        lo, hi = a["f"].min(), a["f"].max()
        for key, title in (("f", f"{name}: f"), ("fit", f"{name}: ∂²Φ/∂x∂y")):
            axes[i].imshow(a[key], cmap="gray", vmin=lo, vmax=hi, extent=(-1, 1, 1, -1))
            axes[i].set_title(title, fontsize=9)
            axes[i].axis("off")
            i += 1
    ax = axes[-1]
    for k, (name, r) in enumerate(result["targets"].items()):
        rel = np.array(r["mc_mae"]) / r["mean_abs_integral"]
        ax.loglog(r["mc_samples"], rel, f"C{k}-", label=f"MC, {name}")
        ax.axhline(r["trained"]["relative"], color=f"C{k}", ls="--", lw=1)
        ax.plot([r["autoint_evaluations_per_box"]], [r["trained"]["relative"]], f"C{k}o")
    plain_log_ticks(ax.xaxis)
    plain_log_ticks(ax.yaxis)
    ax.set(xlabel="evaluations per box", ylabel="relative error", title="AutoInt (dots) vs MC")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")
    save_figure(fig, path)
