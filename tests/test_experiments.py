"""Each experiment at a toy size, with bounds that a wrong implementation would miss."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from autoint_cli.experiments import antiderivative, ct, integral_1d, multivar


def test_1d_integrals_beat_untrained():
    cfg = integral_1d.Config(steps=200, intervals=300)
    r = integral_1d.run(cfg)
    assert r["trained"]["integral_mae"] < 0.05 * r["untrained"]["integral_mae"]
    assert r["trained"]["integral_relative_rmse"] < 0.05
    assert r["trained"]["grad_mae"] < 0.1 * r["untrained"]["grad_mae"]


def test_antiderivative_recovers_sigmoid_and_its_derivative():
    cfg = antiderivative.Config(steps=250, pairs=300)
    r = antiderivative.run(cfg)
    t, u = r["trained"], r["untrained"]
    assert t["fit_mae"] < 0.05 * u["fit_mae"] and t["fit_mae"] < 0.02
    # The derivative was never supervised, yet ∂Φ/∂x must be F' = σ(1 − σ), not F.
    assert t["derivative_mae"] < 0.1 * u["derivative_mae"] and t["derivative_relative_l2"] < 0.2
    a = r["arrays"]
    assert np.abs(a["f_hat"] - a["f"]).max() < 0.05 < np.abs(a["f_hat"] - a["F"]).max()


def test_exact_box_integrals_match_quadrature():
    gen = torch.Generator().manual_seed(0)
    g = multivar.GaussianMixture(2, 3, gen)
    img = multivar.PixelImage(8)
    a = torch.tensor([[-0.9, -0.3], [-1.0, -1.0]], dtype=torch.float64)
    b = torch.tensor([[0.4, 0.75], [1.0, 1.0]], dtype=torch.float64)
    n = 800  # midpoint rule
    for target in (g, img):
        u = (torch.arange(n, dtype=torch.float64) + 0.5) / n
        uu = torch.stack(torch.meshgrid(u, u, indexing="ij"), -1).reshape(-1, 2)
        pts = a[:, None] + uu * (b - a)[:, None]
        quad = target(pts).mean(1) * (b - a).prod(-1)
        assert torch.allclose(target.box_integral(a, b), quad, rtol=2e-3)
    assert img.box_integral(a[1:], b[1:]).item() == pytest.approx(4 * img.img.mean().item())


def test_multivar_box_integrals_from_corners():
    cfg = multivar.Config(
        targets=["gauss2d", "gauss3d"],
        net=multivar.NetConfig(width=32, layers=3, bands=2),
        train=multivar.TrainConfig(steps=150, steps_3d=80, batch=256),
        boxes=64,
        mc_max_log2=6,
    )
    r = multivar.run(cfg)
    for name, t in r["targets"].items():
        assert t["trained"]["relative"] < 0.15 * t["untrained"]["relative"], name
        assert t["mc_samples_for_equal_error"] > t["autoint_evaluations_per_box"], name
        # MC error must fall like N^-1/2 (a broken estimator would not).
        errs = t["mc_mae"]
        assert errs[-1] < 0.35 * errs[0], name


# --- CT ----------------------------------------------------------------------------------------


def _chord_integrals(image, geom, n=401):
    from scipy.ndimage import map_coordinates

    rho, theta = geom[:, :1], geom[:, 1:]
    h = np.sqrt(np.clip(1 - rho**2, 0, None))
    t = np.linspace(-1, 1, n)[None] * h
    col, row = ct.chord_pixels(rho, theta, t, image.shape[0])
    vals = map_coordinates(image, [row, col], order=1)
    return np.trapezoid(vals, t, axis=1)


def test_ct_rays_carry_their_true_angles():
    """Every training ray (and its mirror) must be the line radon measured: integrate the phantom
    along the chord the network is told about and compare with the sinogram value."""
    cfg = ct.Config(size=48, angles=48)
    image = ct.phantom(cfg.size)
    theta = ct.angles_deg(cfg)
    assert np.allclose(theta, np.arange(48) * 3.75)
    sino = ct.sinogram(image, theta)
    columns = np.arange(0, cfg.angles, 8)
    geom, index = ct.rays(cfg, columns, mirror=True)
    assert np.allclose(np.rad2deg(geom[: len(geom) // 2, 1]), theta[index[: len(geom) // 2, 1]])
    target = sino[index[:, 0], index[:, 1]]
    err = np.abs(_chord_integrals(image, geom) - target)
    assert err.max() < 0.03 * target.max()
    # The official labelling (θ = π·m/(n_train − 1) for column k·m) is caught by this check.
    wrong = geom.copy()
    m = index[:, 1] // 8
    wrong[:, 1] = np.pi * m / (len(columns) - 1) + np.where(
        np.arange(len(geom)) < len(m) // 2, 0, np.pi
    )
    assert np.abs(_chord_integrals(image, wrong) - target).max() > 0.1 * target.max()


def test_ct_interpolation_baseline_keeps_measured_columns():
    sino = np.random.default_rng(0).random((16, 16))
    columns = np.arange(0, 16, 4)
    for mode in ("nearest", "linear"):
        out = ct.interpolate_angles(sino, columns, mode)
        assert np.array_equal(out[:, columns], sino[:, columns])
    lin = ct.interpolate_angles(sino, columns, "linear")
    assert np.allclose(lin[:, 2], 0.5 * (sino[:, 0] + sino[:, 4]))


def test_ct_inpaints_better_than_nearest_angle():
    cfg = ct.Config(
        size=32, angles=32, subsample=[8], activations=["swish"], steps=500, rays=256, width=48
    )
    r = ct.run(cfg)
    m = r["networks"]["swish"]["8"]
    nearest = r["baselines"]["nearest angle"]["8"]
    assert m["psnr_train"] > 21
    assert m["psnr_heldout"] > 22
    assert m["psnr_heldout"] > nearest["psnr_heldout"]
    assert m["psnr_fbp"] > r["baselines"]["sparse FBP"]["8"]["psnr_fbp"] + 5


def test_ct_grad_supervision_trains():
    cfg = ct.Config(
        size=24,
        angles=24,
        subsample=[4],
        activations=["swish"],
        supervision="grad",
        steps=60,
        rays=128,
        samples=8,
        width=32,
    )
    r = ct.run(cfg)
    assert r["networks"]["swish"]["4"]["psnr_train"] > 15
