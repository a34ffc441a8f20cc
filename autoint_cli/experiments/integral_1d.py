"""1-D automatic integration (supplement §1, the official ``train_1d_integral.py``).

Fit the grad network ∂Φ/∂x to a known f on [lo, hi], then evaluate definite integrals
Φ(b) − Φ(a) and compare them with the closed form F(b) − F(a) (the constant of integration
cancels). The default f is the official demo's polynomial.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Literal

import torch

from ..config import ConfigValueError
from ..engine import IntegralNetwork, PositionalEncoding, Sequential, definite_integral, mlp
from ..fileio import save_figure
from .common import ReportStep, Table, adam_cosine, e, positive, pyplot


def polynomial(x):
    """f(x) = 0.1x⁵ − 0.2x⁴ + 0.2x³ − 0.4x² + 0.1x (the official demo's signal)."""
    return 0.1 * x**5 - 0.2 * x**4 + 0.2 * x**3 - 0.4 * x**2 + 0.1 * x


def polynomial_integral(x):
    """F with F' = `polynomial` and F(0) = 0."""
    return x**6 / 60 - 0.04 * x**5 + 0.05 * x**4 - 0.4 / 3 * x**3 + 0.05 * x**2


Activation = Literal["swish", "sine", "softplus", "tanh", "sigmoid", "relu"]


@dataclass
class Integral1DConfig:
    steps: int = 1500  # Adam steps fitting ∂Φ/∂x to f
    batch: int = 256  # uniformly drawn training points per step
    lr: float = 2e-3  # Adam learning rate (cosine-decayed to 1 % over the run)
    width: int = 64  # hidden width of Φ
    layers: int = 4  # Linear layers of Φ
    bands: int = 4  # normalised positional-encoding bands on x
    activation: Activation = "swish"  # activation of Φ
    lo: float = -1.0  # domain start
    hi: float = 2.0  # domain end
    intervals: int = 2000  # random test intervals [a, b] ⊂ [lo, hi]
    seed: int = 0  # seeds the network and the data

    def validate(self) -> None:
        positive(self, "steps", "batch", "lr", "width", "layers", "intervals")
        if self.bands < 0:
            raise ConfigValueError("bands", f"must be >= 0, got {self.bands}")
        if not self.hi > self.lo:
            raise ConfigValueError("hi", f"must be > lo ({self.lo}), got {self.hi}")


Config = Integral1DConfig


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


def curves(net: IntegralNetwork, cfg: Integral1DConfig) -> dict:
    """f, ∂Φ/∂x, F and Φ on a grid; F and Φ with their mean removed (the constant is arbitrary)."""
    x = torch.linspace(cfg.lo, cfg.hi, 400, dtype=torch.float64)[:, None]
    with torch.no_grad():
        f_hat = net.grad(x.float(), 0)[:, 0].double()
        phi = net.double()(x)[:, 0]
        net.float()
    F = polynomial_integral(x[:, 0])
    return {
        "x": x[:, 0].numpy(),
        "f": polynomial(x[:, 0]).numpy(),
        "f_hat": f_hat.numpy(),
        "F": (F - F.mean()).numpy(),
        "phi": (phi - phi.mean()).numpy(),
    }


def run(cfg: Integral1DConfig, device: torch.device | None = None, progress: ReportStep = None):
    """Train and evaluate; returns the metrics before and after training (JSON-serialisable,
    except ``arrays``: the curves for the figure)."""
    device = device or torch.device("cpu")
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    net = build_network(cfg).to(device)
    before = integral_errors(net.cpu(), cfg, torch.Generator().manual_seed(cfg.seed + 1))
    net.to(device)
    opt, sched = adam_cosine(net.parameters(), cfg.lr, cfg.steps)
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
            progress(step + 1, cfg.steps, f"loss {loss.item():.2e}")
    seconds = time.perf_counter() - start
    net.cpu()
    after = integral_errors(net, cfg, torch.Generator().manual_seed(cfg.seed + 1))
    return {
        "config": asdict(cfg),
        "untrained": before,
        "trained": after,
        "train_seconds": seconds,
        "arrays": curves(net, cfg),
    }


def tables(result: dict) -> list[Table]:
    cfg = result["config"]
    header = ["network", "mean |error|", "max |error|", "relative RMSE", "mean |∂Φ/∂x − f|"]
    rows = []
    for name in ("untrained", "trained"):
        m = result[name]
        rows.append(
            [
                name,
                e(m["integral_mae"]),
                e(m["integral_max_error"]),
                e(m["integral_relative_rmse"]),
                e(m["grad_mae"]),
            ]
        )
    title = f"Φ(b) − Φ(a) vs F(b) − F(a) over {cfg['intervals']} random intervals"
    return [(title, header, rows)]


def plot(result: dict, path) -> None:
    plt = pyplot()
    a = result["arrays"]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.6), layout="constrained")
    left.plot(a["x"], a["f"], "k", lw=2, label="f (ground truth)")
    left.plot(a["x"], a["f_hat"], "C1--", lw=1.5, label="∂Φ/∂x (grad network)")
    left.set(title="grad network", xlabel="x")
    right.plot(a["x"], a["F"], "k", lw=2, label="F (closed form)")
    right.plot(a["x"], a["phi"], "C0--", lw=1.5, label="Φ (integral network)")
    right.set(title="integral network (mean removed)", xlabel="x")
    for ax in (left, right):
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    m = result["trained"]
    fig.suptitle(f"1-D AutoInt: relative RMSE of Φ(b) − Φ(a) = {m['integral_relative_rmse']:.1e}")
    save_figure(fig, path)
