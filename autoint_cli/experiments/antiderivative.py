"""Supervising the integral network with definite integrals (supplement §4.2, Eq. 16, Fig. 3).

The antiderivative F is the sigmoid, F(x) = 1/(1 + e^−x) on [lo, hi] = [−4, 4]; its derivative
f = F' = σ(x)(1 − σ(x)) is never shown to the network. Training minimises
‖[Φ(x₂) − Φ(x₁)] − [F(x₂) − F(x₁)]‖² over random pairs x₁, x₂ (Eq. 16), i.e. the integral
network itself is supervised, two evaluations per pair. Reported:

- the fit of Φ to F up to a constant: Φ − mean(Φ − F) against F on a grid;
- the error of the grad network ∂Φ/∂x (derived from the same weights) against f = F';
- the error on held-out definite integrals.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import torch

from ..config import ConfigValueError
from ..engine import IntegralNetwork, Linear, PositionalEncoding, Sequential, definite_integral, mlp
from ..fileio import save_figure
from .common import ReportStep, Table, adam_cosine, e, positive, pyplot
from .integral_1d import Activation


def sigmoid(x):
    """F: the antiderivative to learn."""
    return torch.sigmoid(x)


def sigmoid_derivative(x):
    """f = F' = σ(x)(1 − σ(x)): what the grad network should come out as."""
    s = torch.sigmoid(x)
    return s * (1 - s)


@dataclass
class Config:
    steps: int = 2000  # Adam steps on random pairs (x₁, x₂)
    batch: int = 256  # pairs per step
    lr: float = 2e-3  # Adam learning rate (cosine-decayed to 1 % over the run)
    width: int = 64  # hidden width of Φ
    layers: int = 4  # Linear layers of Φ
    bands: int = 2  # normalised positional-encoding bands (on x mapped to [−1, 1])
    activation: Activation = "swish"  # activation of Φ (the supplement uses Swish)
    lo: float = -4.0  # domain start
    hi: float = 4.0  # domain end
    pairs: int = 2000  # held-out random pairs for the definite-integral error
    seed: int = 0  # seeds the network and the data

    def validate(self) -> None:
        positive(self, "steps", "batch", "lr", "width", "layers", "pairs")
        if self.bands < 0:
            raise ConfigValueError("bands", f"must be >= 0, got {self.bands}")
        if not self.hi > self.lo:
            raise ConfigValueError("hi", f"must be > lo ({self.lo}), got {self.hi}")


def build_network(cfg: Config) -> IntegralNetwork:
    # The domain is mapped to [−1, 1] by a frozen first Linear layer, so the encoding sees the
    # same range whatever the domain; the grad network gets the 1/half-width chain-rule factor.
    half, centre = (cfg.hi - cfg.lo) / 2, (cfg.hi + cfg.lo) / 2
    scale = Linear(1, 1)
    with torch.no_grad():
        scale.weight.fill_(1 / half)
        scale.bias.fill_(-centre / half)
    scale.weight.requires_grad_(False)
    scale.bias.requires_grad_(False)
    pe = PositionalEncoding(1, cfg.bands, normalize=True)
    body = Sequential(scale, pe, mlp(pe.out_features, 1, cfg.width, cfg.layers, cfg.activation))
    return IntegralNetwork(body, in_features=1)


def evaluate(net: IntegralNetwork, cfg: Config, gen: torch.Generator) -> dict:
    """Fit up to a constant, derivative error, and held-out definite-integral error."""
    x = torch.linspace(cfg.lo, cfg.hi, 801, dtype=torch.float64)[:, None]
    with torch.no_grad():
        phi = net.double()(x)[:, 0]
        net.float()
        f_hat = net.grad(x.float(), 0)[:, 0].double()
        pairs = cfg.lo + (cfg.hi - cfg.lo) * torch.rand(cfg.pairs, 2, 1, generator=gen)
        pairs = pairs.double()
        est = definite_integral(net, pairs[:, 0], pairs[:, 1], 0, dtype=torch.float64)[:, 0]
    F, f = sigmoid(x[:, 0]), sigmoid_derivative(x[:, 0])
    offset = (phi - F).mean()
    fit = (phi - offset - F).abs()
    true = sigmoid(pairs[:, 1, 0]) - sigmoid(pairs[:, 0, 0])
    return {
        "offset": offset.item(),
        "fit_mae": fit.mean().item(),
        "fit_max_error": fit.max().item(),
        "derivative_mae": (f_hat - f).abs().mean().item(),
        "derivative_max_error": (f_hat - f).abs().max().item(),
        "derivative_relative_l2": ((f_hat - f).norm() / f.norm()).item(),
        "integral_mae": (est - true).abs().mean().item(),
    }, {
        "x": x[:, 0].numpy(),
        "F": F.numpy(),
        "phi": (phi - offset).numpy(),
        "f": f.numpy(),
        "f_hat": f_hat.numpy(),
    }


def run(cfg: Config, device: torch.device | None = None, progress: ReportStep = None) -> dict:
    device = device or torch.device("cpu")
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    net = build_network(cfg)
    before, _ = evaluate(net, cfg, torch.Generator().manual_seed(cfg.seed + 1))
    net.to(device)
    opt, sched = adam_cosine([p for p in net.parameters() if p.requires_grad], cfg.lr, cfg.steps)
    start = time.perf_counter()
    for step in range(cfg.steps):
        x = cfg.lo + (cfg.hi - cfg.lo) * torch.rand(2, cfg.batch, 1, generator=gen)
        x = x.to(device)
        phi = net(x)  # one call on both ends: [2, batch, 1]
        loss = ((phi[1] - phi[0]) - (sigmoid(x[1]) - sigmoid(x[0]))).pow(2).mean()  # Eq. 16
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        if progress is not None:
            progress(step + 1, cfg.steps, f"loss {loss.item():.2e}")
    seconds = time.perf_counter() - start
    net.cpu()
    after, arrays = evaluate(net, cfg, torch.Generator().manual_seed(cfg.seed + 1))
    return {
        "config": asdict(cfg),
        "untrained": before,
        "trained": after,
        "train_seconds": seconds,
        "arrays": arrays,
    }


def tables(result: dict) -> list[Table]:
    header = [
        "network",
        "|Φ−c−F| mean",
        "|Φ−c−F| max",
        "|∂Φ/∂x−F'| mean",
        "|∂Φ/∂x−F'| max",
        "∂Φ/∂x rel. L2",
        "∫ held-out mean",
    ]
    rows = []
    for name in ("untrained", "trained"):
        m = result[name]
        rows.append(
            [name]
            + [
                e(m[k])
                for k in (
                    "fit_mae",
                    "fit_max_error",
                    "derivative_mae",
                    "derivative_max_error",
                    "derivative_relative_l2",
                    "integral_mae",
                )
            ]
        )
    cfg = result["config"]
    title = (
        f"Integral network supervised with definite integrals of F = sigmoid on "
        f"[{cfg['lo']:g}, {cfg['hi']:g}] (Eq. 16)"
    )
    return [(title, header, rows)]


def plot(result: dict, path) -> None:
    plt = pyplot()
    a = result["arrays"]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.6), layout="constrained")
    left.plot(a["x"], a["F"], "k", lw=2, label="ground truth F = sigmoid")
    left.plot(a["x"], a["phi"], "C0--", lw=1.5, label="network output Φ (offset removed)")
    left.set(title="integral network (supervised, Fig. 3)", xlabel="input", ylabel="output")
    right.plot(a["x"], a["f"], "k", lw=2, label="F' = σ(1 − σ)")
    right.plot(a["x"], a["f_hat"], "C1--", lw=1.5, label="∂Φ/∂x (grad network)")
    right.set(title="its derivative (never supervised)", xlabel="input")
    for ax in (left, right):
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    save_figure(fig, path)
