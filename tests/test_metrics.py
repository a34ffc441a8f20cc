"""PSNR, SSIM (against a hand-written tf.image.ssim) and LPIPS (against the issue's values)."""

import math

import numpy as np
import pytest
from scipy.signal import convolve2d

from autoint_cli.evaluation.metrics import LpipsUnavailable, build_lpips, lpips_protocol, psnr, ssim


def grid_image(h=96, w=128):
    """The issue's base image: channel c is 0.5 + 0.5·sin(x/7 + c)·cos(y/11 − c)."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    img = np.stack([0.5 + 0.5 * np.sin(x / 7 + c) * np.cos(y / 11 - c) for c in range(3)], -1)
    return img, x, y


def test_psnr_identical_is_inf_and_known_mse():
    img, _, _ = grid_image()
    assert psnr(img, img) == math.inf
    a, b = np.full((4, 5, 3), 0.5), np.full((4, 5, 3), 0.6)  # MSE 0.01
    assert psnr(a, b) == pytest.approx(20.0, abs=1e-9)
    rng = np.random.default_rng(0)
    p = rng.uniform(size=(8, 8, 3))
    g = np.clip(p + rng.normal(0, 0.05, p.shape), 0, 1)
    assert psnr(p, g) == pytest.approx(-10 * np.log10(np.mean((p - g) ** 2)))


def test_psnr_accepts_uint8_and_refuses_bad_input():
    a = np.zeros((2, 2, 3), np.uint8)
    b = np.full((2, 2, 3), 255, np.uint8)
    assert psnr(a, b) == pytest.approx(0.0)
    with pytest.raises(ValueError, match="clip renders"):
        psnr(np.full((2, 2), 1.5), np.ones((2, 2)))
    with pytest.raises(ValueError, match="differ in shape"):
        psnr(np.ones((2, 2)), np.ones((2, 3)))


def tf_ssim(a: np.ndarray, b: np.ndarray) -> float:
    """tf.image.ssim by hand: 11×11 Gaussian (σ=1.5), 'VALID' windows, per channel, then mean."""
    t = np.arange(11) - 5.0
    g = np.exp(-(t**2) / (2 * 1.5**2))
    g /= g.sum()
    win = np.outer(g, g)
    c1, c2 = 0.01**2, 0.03**2
    out = []
    for c in range(a.shape[2]):
        x, y = a[..., c], b[..., c]

        def f(z):
            return convolve2d(z, win, mode="valid")

        mx, my = f(x), f(y)
        sxx, syy, sxy = f(x * x) - mx**2, f(y * y) - my**2, f(x * y) - mx * my
        lum = (2 * mx * my + c1) / (mx**2 + my**2 + c1)
        cs = (2 * sxy + c2) / (sxx + syy + c2)
        out.append(np.mean(lum * cs))
    return float(np.mean(out))


def test_ssim_identical_is_one():
    img, _, _ = grid_image(32, 40)
    assert ssim(img, img) == pytest.approx(1.0, abs=1e-12)


def test_ssim_of_a_shifted_image_matches_tf_formula():
    img, _, _ = grid_image(48, 64)
    shifted = np.roll(img, 3, axis=1)
    want = tf_ssim(img, shifted)
    assert 0.3 < want < 0.99  # a real difference, not a trivial case
    assert ssim(img, shifted) == pytest.approx(want, abs=1e-7)
    rng = np.random.default_rng(1)
    noisy = np.clip(img + rng.normal(0, 0.1, img.shape), 0, 1)
    assert ssim(noisy, img) == pytest.approx(tf_ssim(noisy, img), abs=1e-7)


def test_ssim_needs_an_11px_window():
    with pytest.raises(ValueError, match="11×11"):
        ssim(np.zeros((8, 20, 3)), np.zeros((8, 20, 3)))


@pytest.fixture(scope="module")
def alex():
    try:
        return build_lpips("alex")
    except LpipsUnavailable as e:
        pytest.skip(str(e))


def test_lpips_reference_values_alexnet(alex):
    base, x, y = grid_image()
    rolled = np.roll(base, 3, axis=1)
    bumped = np.clip(base + 0.15 * np.sign(np.sin(1.3 * x + 0.7 * y))[..., None], 0, 1)
    gray = np.full_like(base, 0.5)
    assert alex(base, rolled) == pytest.approx(0.031056, abs=1e-4)
    assert alex(base, bumped) == pytest.approx(0.824591, abs=1e-4)
    assert alex(base, gray) == pytest.approx(1.014653, abs=1e-4)
    assert alex(base, base) == pytest.approx(0.0, abs=1e-7)
    assert "AlexNet" in alex.protocol and "[-1, 1]" in alex.protocol


def test_lpips_vgg_identical_is_zero_and_shift_is_positive():
    try:
        vgg = build_lpips("vgg")
    except LpipsUnavailable as e:
        pytest.skip(str(e))
    base, _, _ = grid_image(64, 64)
    assert vgg(base, base) == pytest.approx(0.0, abs=1e-7)
    assert vgg(base, np.roll(base, 3, axis=1)) > 0.01


def test_lpips_without_weights_is_unavailable_not_a_number(tmp_path, monkeypatch):
    monkeypatch.setenv("AUTOINT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    with pytest.raises(LpipsUnavailable, match=r"^LPIPS unavailable: "):
        build_lpips("alex")


def test_lpips_protocol_names_the_backbone():
    assert lpips_protocol("vgg").startswith("LPIPS v0.1") and "VGG16" in lpips_protocol("vgg")
