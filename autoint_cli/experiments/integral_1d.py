"""1-D automatic integration (supplement §1, the official ``train_1d_integral.py``).

Fit the grad network ∂Φ/∂x to a known f on [lo, hi], then evaluate definite integrals
Φ(b) − Φ(a) and compare them with the closed form F(b) − F(a) (the constant of integration
cancels). The default f is the official demo's polynomial.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import torch

from ..engine import IntegralNetwork, PositionalEncoding, Sequential, definite_integral, mlp


def polynomial(x):
    """f(x) = 0.1x⁵ − 0.2x⁴ + 0.2x³ − 0.4x² + 0.1x (the official demo's signal)."""
    return 0.1 * x**5 - 0.2 * x**4 + 0.2 * x**3 - 0.4 * x**2 + 0.1 * x


def polynomial_integral(x):
    """F with F' = `polynomial` and F(0) = 0."""
    return x**6 / 60 - 0.04 * x**5 + 0.05 * x**4 - 0.4 / 3 * x**3 + 0.05 * x**2


@dataclass
class Integral1DConfig:
    steps: int = 1500  # Adam steps fitting ∂Φ/∂x to f
    batch: int = 256  # uniformly drawn training points per step
    lr: float = 2e-3  # Adam learning rate (cosine-decayed to 1 % over the run)
    width: int = 64  # hidden width of Φ
    layers: int = 4  # Linear layers of Φ
    bands: int = 4  # normalised positional-encoding bands on x
    activation: str = "swish"  # activation of Φ (swish, sine, softplus, tanh, sigmoid, relu)
    lo: float = -1.0  # domain start
    hi: float = 2.0  # domain end
    intervals: int = 2000  # random test intervals [a, b] ⊂ [lo, hi]
    seed: int = 0  # seeds the network and the data


def build_network(cfg: Integral1DConfig) -> IntegralNetwork:
    pe = PositionalEncoding(1, cfg.bands, normalize=True)
    body = Sequential(pe, mlp(pe.out_features, 1, cfg.width, cfg.layers, cfg.activation))
    return IntegralNetwork(body, in_features=1)


def integral_errors(net: IntegralNetwork, cfg: Integral1DConfig, gen: torch.Generator) -> dict:
    """Errors of Φ(b) − Φ(a) against F(b) − F(a) over random intervals, and of ∂Φ/∂x against f."""
    span = cfg.hi - cfg.lo
    ab = cfg.lo + span * torch.rand(cfg.intervals, 2, 1, generator=gen, dtype=torch.float64)
    a, b = ab[:, 0], ab[:, 1]
    with torch.no_grad():
        est = definite_integral(net, a, b, dims=0, dtype=torch.float64)[:, 0]
        x = torch.linspace(cfg.lo, cfg.hi, 1001, dtype=torch.float64)[:, None]
        f_hat = net.grad(x.float(), 0)[:, 0].double()
    true = polynomial_integral(b[:, 0]) - polynomial_integral(a[:, 0])
    err = (est - true).abs()
    f_err = (f_hat - polynomial(x[:, 0])).abs()
    return {
        "integral_mae": err.mean().item(),
        "integral_max_error": err.max().item(),
        "integral_relative_rmse": (err.pow(2).mean().sqrt() / true.pow(2).mean().sqrt()).item(),
        "grad_mae": f_err.mean().item(),
    }


def run(cfg: Integral1DConfig, device: torch.device | None = None, progress=None) -> dict:
    """Train and evaluate; returns the metrics before and after training (JSON-serialisable)."""
    device = device or torch.device("cpu")
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    net = build_network(cfg).to(device)
    before = integral_errors(net.cpu(), cfg, torch.Generator().manual_seed(cfg.seed + 1))
    net.to(device)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.steps, eta_min=cfg.lr * 0.01)
    start = time.perf_counter()
    for step in range(cfg.steps):
        x = cfg.lo + (cfg.hi - cfg.lo) * torch.rand(cfg.batch, 1, generator=gen)
        x = x.to(device)
        loss = (net.grad(x, 0) - polynomial(x)).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        if progress is not None:
            progress(step + 1, cfg.steps, loss.item())
    seconds = time.perf_counter() - start
    after = integral_errors(net.cpu(), cfg, torch.Generator().manual_seed(cfg.seed + 1))
    return {"config": asdict(cfg), "untrained": before, "trained": after, "train_seconds": seconds}
