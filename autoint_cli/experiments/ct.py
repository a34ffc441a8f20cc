"""Sparse-view computed tomography (supplement §4.1, Fig. 2; the official
``train_sparse_tomography.py`` with its angle mis-registration fixed).

Data: the Shepp–Logan phantom resized to ``size``², its sinogram from ``skimage.transform.radon``
at ``angles`` angles θ_j = 180°·j/angles (``circle=True``). Detector bin i sits at
ρ_i = (i − size//2)/(size/2) (skimage's rotation centre), and its ray is the chord
t ∈ [−h, h], h = √(1 − ρ²), through the unit disc; in image coordinates (column, row) the ray
is ``centre + size/2 · (ρ cos θ + t sin θ, −ρ sin θ + t cos θ)`` (`chord_pixels`, checked
against radon in the tests). The measured value is the sinogram entry × 2/size (a line integral
in the units where the image spans 2).

Model: Φ(ρ, θ̂, t) (encoding: `build_network`) with θ̂ = θ/π − 1 (θ ∈ [0, 2π) maps to
[−1, 1)); the grad network ∂Φ/∂t is the density along the ray. Training sees every ``k``-th
angle only, each labelled with its *true* angle (the official script labelled column 4k with
πk/15, up to 8.6° off). With ``mirror`` each measured ray is also shown as its mirror
(−ρ, θ + π), the same line traversed backwards (radon(θ + 180°)[i] = radon(θ)[size − i]), so
no test angle is an extrapolation.

Supervision (``supervision``): ``grad`` fits the chord integral of the grad network by stratified
sampling, 2h·mean_s ∂Φ/∂t(ρ, θ̂, t_s) (the paper's AutoInt training; the official script does the
same with autograd); ``integral`` fits Φ(h) − Φ(−h), the same integral in closed form (Eq. 16).
Either way the sinogram is then rendered with the integral network, two evaluations per ray,
Φ(ρ, θ̂, h) − Φ(ρ, θ̂, −h), at every angle; the missing columns are inpainted from it.

Metrics (per activation × subsampling): PSNR and SSIM of the inpainted columns against the
held-out ground truth, and of the filtered back-projection (``iradon``) of the inpainted
sinogram against the FBP of the full sinogram. Baselines: nearest-angle and linear-in-angle
interpolation of the measured columns (with the same mirror rule), and FBP of the sparse
sinogram alone.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Literal

import numpy as np
import torch

from ..config import ConfigValueError
from ..engine import (
    Concat,
    IntegralNetwork,
    PositionalEncoding,
    Select,
    Sequential,
    definite_integral,
    mlp,
)
from ..fileio import save_figure
from ..metrics.quality import psnr
from .common import ReportStep, Table, adam_cosine, positive, pyplot
from .integral_1d import Activation


@dataclass
class Config:
    size: int = 64  # phantom side in pixels = detector bins
    angles: int = 64  # projection angles over [0°, 180°)
    subsample: list[int] = field(default_factory=lambda: [4, 8, 16])  # keep every k-th angle
    activations: list[Activation] = field(
        default_factory=lambda: ["swish", "sine", "relu", "softplus"]
    )  # the networks compared (Fig. 2)
    supervision: Literal["grad", "integral"] = "integral"  # chord integral of ∂Φ/∂t: samples/exact
    samples: int = 16  # stratified samples per chord (grad supervision)
    mirror: bool = True  # also train on each ray's mirror (−ρ, θ + π): the same line
    steps: int = 2000  # Adam steps per network
    rays: int = 512  # training rays per step (capped at the number measured)
    lr: float = 3e-3  # Adam learning rate (cosine-decayed to 1 % over the run)
    width: int = 64  # hidden width of Φ
    layers: int = 4  # Linear layers of Φ
    bands: int = 6  # positional-encoding bands on ρ (plain) and t (normalised)
    theta_bands: int = 4  # normalised encoding bands on θ̂ (fewer: smoother across angles)
    w0: float = 30.0  # frequency of the sine activation (SIREN)
    seed: int = 0  # seeds the networks and the sampling

    def validate(self) -> None:
        positive(self, "size", "angles", "samples", "steps", "rays", "lr", "width", "layers")
        if not self.subsample or any(k < 1 or k > self.angles for k in self.subsample):
            raise ConfigValueError("subsample", f"factors must be in 1…angles: {self.subsample}")
        if not self.activations:
            raise ConfigValueError("activations", "needs at least one activation")
        for name in ("bands", "theta_bands"):
            if getattr(self, name) < 0:
                raise ConfigValueError(name, f"must be >= 0, got {getattr(self, name)}")


# --- data ------------------------------------------------------------------------------------


def phantom(size: int) -> np.ndarray:
    """The Shepp–Logan phantom resized to [size, size], values in [0, 1]."""
    from skimage.data import shepp_logan_phantom
    from skimage.transform import resize

    image = resize(shepp_logan_phantom(), (size, size), anti_aliasing=True)
    # radon(circle=True) assumes nothing outside the inscribed circle (its own test of it):
    # resizing leaks a little there, so clear it.
    yy, xx = np.ogrid[:size, :size]
    image[(yy - size // 2) ** 2 + (xx - size // 2) ** 2 > (size // 2) ** 2] = 0
    return image


def angles_deg(cfg: Config) -> np.ndarray:
    """The true angle of every sinogram column, degrees: 180·j/angles."""
    return np.arange(cfg.angles) * 180.0 / cfg.angles


def sinogram(image: np.ndarray, theta_deg: np.ndarray) -> np.ndarray:
    """Line integrals [bins, angles] in units where the image spans 2 (radon × 2/size)."""
    from skimage.transform import radon

    return radon(image, theta=theta_deg, circle=True) * (2.0 / image.shape[0])


def detector_rho(size: int) -> np.ndarray:
    """ρ of every detector bin, measured from skimage's rotation centre size//2."""
    return (np.arange(size) - size // 2) / (size / 2)


def chord_pixels(rho, theta_rad, t, size: int):
    """Pixel (column, row) of the point t on the ray (ρ, θ): the geometry radon uses."""
    c, s = np.cos(theta_rad), np.sin(theta_rad)
    centre, half = size // 2, size / 2
    return centre + half * (rho * c + t * s), centre + half * (-rho * s + t * c)


def rays(cfg: Config, columns: np.ndarray, mirror: bool) -> tuple[np.ndarray, np.ndarray]:
    """Rays of the given sinogram columns: (ρ, θ [rad]) [R, 2] and their (bin, column) [R, 2].

    With ``mirror`` every ray is followed by its mirror (−ρ, θ + π), which has the same value.
    """
    rho = detector_rho(cfg.size)
    theta = np.deg2rad(angles_deg(cfg))
    i, j = np.meshgrid(np.arange(cfg.size), columns, indexing="ij")
    i, j = i.ravel(), j.ravel()
    geom, index = [np.stack([rho[i], theta[j]], -1)], [np.stack([i, j], -1)]
    if mirror:
        keep = i > 0  # bin 0 (ρ = −1) has no mirror bin; its chord has zero length anyway
        geom.append(np.stack([-rho[i[keep]], theta[j[keep]] + np.pi], -1))
        index.append(np.stack([i[keep], j[keep]], -1))
    return np.concatenate(geom), np.concatenate(index)


def chord_inputs(geom: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Network inputs (ρ, θ̂, t) at both ends of each chord and the half-length h: geom [R, 2]."""
    rho, theta = geom[:, 0], geom[:, 1]
    h = (1 - rho**2).clamp(min=0).sqrt()
    base = torch.stack([rho, theta / np.pi - 1, torch.zeros_like(rho)], -1)
    lo, hi = base.clone(), base.clone()
    lo[:, 2], hi[:, 2] = -h, h
    return lo, hi, h


# --- model -----------------------------------------------------------------------------------


def build_network(cfg: Config, activation: str) -> IntegralNetwork:
    """Φ(ρ, θ̂, t) = MLP([PE(ρ), PE_norm(θ̂), PE_norm(t)]).

    Only t is integrated, so only t's encoding must be normalised (bounded ∂/∂t, the paper's
    grad-mode encoding); ρ and θ̂ are conditioning inputs without tangents. ρ gets the plain
    encoding (sharp edges across the detector fit far better in the step budget); θ̂ gets
    fewer bands, since it is the axis the network must interpolate across.
    """
    rho = Sequential(Select([0]), PositionalEncoding(1, cfg.bands, normalize=False))
    theta = Sequential(Select([1]), PositionalEncoding(1, cfg.theta_bands, normalize=True))
    t = Sequential(Select([2]), PositionalEncoding(1, cfg.bands, normalize=True))
    features = 2 * (1 + 2 * cfg.bands) + 1 + 2 * cfg.theta_bands
    trunk = mlp(features, 1, cfg.width, cfg.layers, activation, w0=cfg.w0)
    return IntegralNetwork(Sequential(Concat(rho, theta, t), trunk), in_features=3)


def predict_train(net: IntegralNetwork, lo, hi, h, cfg: Config, gen) -> torch.Tensor:
    """The chord integrals the loss sees: [R]."""
    if cfg.supervision == "integral":
        return (net(hi) - net(lo))[:, 0]
    s = cfg.samples
    # drawn on the experiment's one seeded CPU stream, then moved to the net's device
    u = (torch.arange(s) + torch.rand(lo.shape[0], s, generator=gen)) / s  # stratified in [0, 1)
    u = u.to(lo.device)
    x = lo[:, None, :].repeat(1, s, 1)
    x[..., 2] = -h[:, None] + 2 * h[:, None] * u
    return 2 * h * net.grad(x, 2)[..., 0].mean(1)


def render(net: IntegralNetwork, cfg: Config) -> np.ndarray:
    """The full sinogram [bins, angles] from the integral network, 2 evaluations per ray."""
    geom, index = rays(cfg, np.arange(cfg.angles), mirror=False)
    lo, hi, _ = chord_inputs(torch.from_numpy(geom))
    with torch.no_grad():
        val = definite_integral(net, lo, hi, dims=2, dtype=torch.float64)[:, 0].numpy()
    out = np.zeros((cfg.size, cfg.angles))
    out[index[:, 0], index[:, 1]] = val
    return out


def train(net, sino, columns, cfg: Config, gen, progress, done, total, label) -> float:
    device = next(net.parameters()).device
    geom, index = rays(cfg, columns, cfg.mirror)
    lo, hi, h = chord_inputs(torch.from_numpy(geom).float().to(device))
    target = torch.from_numpy(sino[index[:, 0], index[:, 1]]).float().to(device)
    opt, sched = adam_cosine(net.parameters(), cfg.lr, cfg.steps)
    n = min(cfg.rays, len(target))
    loss = torch.tensor(0.0)
    for step in range(cfg.steps):
        pick = torch.randperm(len(target), generator=gen)[:n].to(device)
        pred = predict_train(net, lo[pick], hi[pick], h[pick], cfg, gen)
        loss = (pred - target[pick]).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        if progress is not None and (step % 10 == 9 or step == cfg.steps - 1):
            progress(done + step + 1, total, f"{label} loss {loss.item():.2e}")
    return loss.item()


# --- baselines and metrics -------------------------------------------------------------------


def interpolate_angles(sino: np.ndarray, columns: np.ndarray, mode: str) -> np.ndarray:
    """Fill every column from the measured ``columns`` by ``nearest`` or ``linear`` interpolation
    in angle, using the mirror rule so that angles past the last measured one wrap to 180°."""
    size, n = sino.shape
    flip = np.zeros_like(sino[:, columns])
    flip[1:] = sino[:, columns][::-1][:-1]  # column at θ + 180°: bin i ← bin size − i
    known_pos = np.concatenate([columns, columns + n])  # positions in units of one angle step
    known = np.concatenate([sino[:, columns], flip], 1)
    out = np.empty_like(sino)
    for j in range(n):
        d = known_pos - j
        if mode == "nearest":
            out[:, j] = known[:, np.argmin(np.abs(d))]
        else:
            left = np.where(d <= 0, d, -np.inf).argmax()
            right = np.where(d >= 0, d, np.inf).argmin()
            if known_pos[left] == known_pos[right]:
                out[:, j] = known[:, left]
            else:
                w = (j - known_pos[left]) / (known_pos[right] - known_pos[left])
                out[:, j] = (1 - w) * known[:, left] + w * known[:, right]
    return out


def fbp(sino: np.ndarray, theta_deg: np.ndarray) -> np.ndarray:
    from skimage.transform import iradon

    size = sino.shape[0]
    return iradon(sino / (2.0 / size), theta=theta_deg, filter_name="ramp", circle=True)


def scores(estimate: np.ndarray, sino: np.ndarray, columns: np.ndarray, ref_fbp, theta) -> dict:
    """PSNR/SSIM on the held-out columns and of the FBP of the inpainted sinogram."""
    from skimage.metrics import structural_similarity

    held = np.setdiff1d(np.arange(sino.shape[1]), columns)
    inpainted = sino.copy()
    inpainted[:, held] = estimate[:, held]
    rng = float(sino.max() - sino.min())
    recon = fbp(inpainted, theta)
    fbp_rng = float(ref_fbp.max() - ref_fbp.min())
    return (
        {
            "psnr_heldout": psnr(estimate[:, held], sino[:, held], rng),
            "ssim_heldout": float(
                structural_similarity(estimate[:, held], sino[:, held], data_range=rng)
            ),
            "psnr_fbp": psnr(recon, ref_fbp, fbp_rng),
            "ssim_fbp": float(structural_similarity(recon, ref_fbp, data_range=fbp_rng)),
        },
        inpainted,
        recon,
    )


def run(cfg: Config, device: torch.device | None = None, progress: ReportStep = None) -> dict:
    device = device or torch.device("cpu")
    gen = torch.Generator().manual_seed(cfg.seed)
    image = phantom(cfg.size)
    theta = angles_deg(cfg)
    sino = sinogram(image, theta)
    ref_fbp = fbp(sino, theta)
    results: dict = {"networks": {}, "baselines": {}}
    arrays: dict = {"phantom": image, "sinogram": sino, "fbp_full": ref_fbp, "inpainted": {}}
    total = cfg.steps * len(cfg.subsample) * len(cfg.activations)
    done = 0
    for k in cfg.subsample:
        columns = np.arange(0, cfg.angles, k)
        for mode in ("nearest", "linear"):
            m, _, _ = scores(interpolate_angles(sino, columns, mode), sino, columns, ref_fbp, theta)
            results["baselines"].setdefault(f"{mode} angle", {})[str(k)] = m
        sparse = fbp(sino[:, columns], theta[columns])
        rng = float(ref_fbp.max() - ref_fbp.min())
        results["baselines"].setdefault("sparse FBP", {})[str(k)] = {
            "psnr_fbp": psnr(sparse, ref_fbp, rng),
        }
        for act in cfg.activations:
            torch.manual_seed(cfg.seed)
            net = build_network(cfg, act)
            start = time.perf_counter()
            loss = train(net.to(device), sino, columns, cfg, gen, progress, done, total, act)
            seconds = time.perf_counter() - start
            done += cfg.steps
            est = render(net.cpu(), cfg)
            m, inpainted, recon = scores(est, sino, columns, ref_fbp, theta)
            m.update(
                psnr_train=psnr(est[:, columns], sino[:, columns], float(np.ptp(sino))),
                final_loss=loss,
                train_seconds=seconds,
            )
            results["networks"].setdefault(act, {})[str(k)] = m
            arrays["inpainted"][(act, k)] = (inpainted, recon, est)
    registration = [{"column": int(j), "angle_deg": float(theta[j])} for j in range(cfg.angles)]
    return {"config": asdict(cfg), **results, "angles": registration, "arrays": arrays}


def tables(result: dict) -> list[Table]:
    ks = result["config"]["subsample"]
    out = []
    for metric, title in (
        ("psnr_heldout", "Inpainted sinogram, held-out angles: PSNR (dB) / SSIM"),
        ("psnr_fbp", "FBP of the inpainted sinogram vs FBP of the full one: PSNR (dB) / SSIM"),
    ):
        ssim_key = metric.replace("psnr", "ssim")
        header = ["activation"] + [f"{k}×" for k in ks]
        rows = []
        for group in ("networks", "baselines"):
            for name, per_k in result[group].items():
                if metric not in per_k[str(ks[0])]:
                    continue
                cells = []
                for k in ks:
                    m = per_k[str(k)]
                    cell = f"{m[metric]:.2f}"
                    if ssim_key in m:
                        cell += f" / {m[ssim_key]:.3f}"
                    cells.append(cell)
                rows.append([name if group == "networks" else f"({name})", *cells])
        out.append((title, header, rows))
    return out


def plot(result: dict, path) -> None:
    """Fig. 2's layout: rows = subsampling, columns = GT then each activation (sinograms), and
    the centre-bin scanline across angles; a second block of FBP reconstructions."""
    plt = pyplot()
    cfg = result["config"]
    a = result["arrays"]
    ks, acts = cfg["subsample"], cfg["activations"]
    cols = len(acts) + 2
    fig, axes = plt.subplots(
        2 * len(ks), cols, figsize=(2.3 * cols, 2.3 * 2 * len(ks)), layout="constrained"
    )
    axes = np.atleast_2d(axes)
    sino, ref = a["sinogram"], a["fbp_full"]
    centre = cfg["size"] // 2
    for r, k in enumerate(ks):
        top, bottom = axes[2 * r], axes[2 * r + 1]
        columns = np.arange(0, cfg["angles"], k)
        sparse = np.zeros_like(sino)
        sparse[:, columns] = sino[:, columns]
        top[0].imshow(sparse, cmap="gray", aspect="auto")
        top[0].set_title(f"GT, {k}× subsampled", fontsize=8)
        bottom[0].imshow(ref, cmap="gray")
        bottom[0].set_title("FBP, all angles", fontsize=8)
        for c, act in enumerate(acts, start=1):
            inpainted, recon, est = a["inpainted"][(act, k)]
            m = result["networks"][act][str(k)]
            top[c].imshow(inpainted, cmap="gray", aspect="auto", vmin=sino.min(), vmax=sino.max())
            top[c].set_title(f"{act}: {m['psnr_heldout']:.1f} dB", fontsize=8)
            bottom[c].imshow(recon, cmap="gray", vmin=ref.min(), vmax=ref.max())
            bottom[c].set_title(f"{act} FBP: {m['psnr_fbp']:.1f} dB", fontsize=8)
            top[-1].plot(est[centre], lw=1, label=act)  # the network at every angle
        top[-1].plot(sino[centre], "k", lw=1.5, label="GT")
        top[-1].plot(columns, sino[centre, columns], "k.", ms=4)
        top[-1].set_title("centre bin vs angle", fontsize=8)
        top[-1].legend(fontsize=5)
        bottom[-1].axis("off")
        for ax in (*top[:-1], *bottom[:-1]):
            ax.set_xticks([])
            ax.set_yticks([])
    save_figure(fig, path)
