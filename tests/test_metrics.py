"""PSNR, SSIM (against a hand-written tf.image.ssim) and LPIPS (against the lpips package where
it is importable, known values, and the smallest image each backbone takes)."""

import importlib.util
import math
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.signal import convolve2d

from autoint_cli.cli.main import main
from autoint_cli.data import builtin
from autoint_cli.evaluation import read_metrics_json
from autoint_cli.metrics import (
    MIN_SIZE,
    LpipsModel,
    LpipsNet,
    LpipsUnavailable,
    build_lpips,
    lpips_protocol,
    psnr,
    skip_note,
    ssim,
)
from autoint_cli.metrics import lpips_metric as L
from autoint_cli.metrics import weights as W
from autoint_cli.metrics.backbones import FEATURES

from .test_training import TINY


def grid_image(h=96, w=128):
    """The base test image: channel c is 0.5 + 0.5·sin(x/7 + c)·cos(y/11 − c)."""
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


# --------------------------------------------------------------------------- LPIPS, no cache


def random_trunk(net: str, seed: int = 0) -> dict[str, np.ndarray]:
    """A complete ``features`` state_dict with torch's default (random) initialisation."""
    torch.manual_seed(seed)
    return {k: v.numpy() for k, v in FEATURES[net]().state_dict().items()}


@pytest.fixture(scope="module")
def lpips_package():
    """The lpips package (0.1.4), imported with a stand-in for torchvision where torchvision does
    not import: lpips takes only ``models.alexnet/vgg16(...).features`` from it."""
    if importlib.util.find_spec("lpips") is None:
        pytest.skip("the lpips package is not installed (the comparison needs it)")
    try:
        importlib.import_module("torchvision")
    except Exception:  # absent, or a build that does not match this torch
        tv, models = types.ModuleType("torchvision"), types.ModuleType("torchvision.models")

        def constructor(net):
            return lambda pretrained=False, **_: types.SimpleNamespace(features=FEATURES[net]())

        models.alexnet, models.vgg16 = constructor("alex"), constructor("vgg")
        tv.models = models
        saved = {k: sys.modules.pop(k) for k in list(sys.modules) if k.startswith("torchvision")}
        sys.modules.update({"torchvision": tv, "torchvision.models": models})
        try:
            import lpips
        finally:
            for k in ("torchvision", "torchvision.models"):
                sys.modules.pop(k, None)
            sys.modules.update(saved)
        return lpips
    import lpips

    return lpips


@pytest.mark.parametrize("net", ["alex", "vgg"])
def test_lpips_equals_the_lpips_package(lpips_package, net):
    trunk = random_trunk(net, seed=3)
    ours = LpipsNet(net, trunk)
    ref = lpips_package.LPIPS(net=net, pretrained=True, pnet_rand=True, verbose=False)
    # lpips holds features[i] as net.slice<k>.<i>
    ref.net.load_state_dict(
        {k: torch.from_numpy(trunk[k.split(".", 1)[1]]) for k in ref.net.state_dict()}, strict=True
    )
    ref.eval()
    for k in range(5):  # our shipped linear layers are lpips's own
        assert torch.equal(getattr(ours, f"lin{k}"), getattr(ref, f"lin{k}").model[1].weight)
    gen = torch.Generator().manual_seed(1)
    for shape in [(2, 3, 64, 64), (1, 3, 40, 72)]:
        x = torch.rand(shape, generator=gen)
        y = (x + 0.2 * torch.randn(shape, generator=gen)).clamp(0, 1)
        with torch.no_grad():
            got, want = ours(x, y), ref(x, y, normalize=True).reshape(-1)
        assert got.shape == (shape[0],) and torch.all(want > 1e-3)  # a real distance
        assert torch.max(torch.abs(got - want)).item() <= 1e-6


def test_shipped_linear_layers_are_pinned_copies():
    for net in ("alex", "vgg"):
        path = L.linear_layers_path(net)
        assert path.parent.name == "lpips_weights" and path.stat().st_size < 16_000
        assert [tuple(w.shape) for w in L.load_linear_layers(net)] == [
            (1, c, 1, 1) for c in L.CHANNELS[net]
        ]
        assert (path.parent / "LPIPS_LICENSE.txt").read_text().count("Richard Zhang") == 1
    spec = importlib.util.find_spec("lpips")
    if spec is not None:  # byte for byte the package's files
        theirs = Path(spec.origin).parent / "weights" / "v0.1"
        for net in ("alex", "vgg"):
            assert (theirs / f"{net}.pth").read_bytes() == L.linear_layers_path(net).read_bytes()


def test_identical_images_give_zero_and_order_does_not_matter():
    model = LpipsModel("alex", LpipsNet("alex", random_trunk("alex")), "cpu", "random", "test")
    img, _, _ = grid_image(48, 48)
    assert model(img, img) == 0.0
    other = np.roll(img, 5, axis=0)
    assert model(img, other) > 0 and model(img, other) == pytest.approx(model(other, img))


@pytest.mark.parametrize("net", ["alex", "vgg"])
def test_images_under_the_smallest_input_get_no_lpips(net):
    """MIN_SIZE is the exact threshold: the trunk runs at it and fails one pixel below it."""
    model = LpipsModel(net, LpipsNet(net, random_trunk(net)), "cpu", "random", "test")
    m = MIN_SIZE[net]
    rng = np.random.default_rng(0)
    big, small = rng.random((m, m + 9, 3)), rng.random((m + 9, m - 1, 3))
    assert model(big, big[::-1].copy()) > 0
    assert model(small, small[::-1].copy()) is None
    with pytest.raises(RuntimeError):  # what eval used to show as a traceback
        model.model(torch.rand(1, 3, m - 1, m + 9), torch.rand(1, 3, m - 1, m + 9))
    assert model.skip_note == skip_note(net) and f"under {m} px" in skip_note(net)


def test_lpips_without_the_lpips_package_or_torchvision(tmp_path):
    """autoint's LPIPS imports neither (a fresh interpreter, a random trunk in the cache)."""
    code = f"""
import os, sys, numpy as np
os.environ["AUTOINT_CACHE"] = {str(tmp_path)!r}
from autoint_cli.metrics import build_lpips, weights as W
from autoint_cli.metrics.backbones import FEATURES
state = {{k: v.numpy() for k, v in FEATURES["vgg"]().state_dict().items()}}
W.save_backbone(state, "vgg", W.cached_backbone_path("vgg"), "random")
d = build_lpips("vgg")(np.zeros((16, 16, 3)), np.ones((16, 16, 3)))
print(d > 0, sorted(m for m in sys.modules if m.split(".")[0] in ("lpips", "torchvision")))
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["True", "[]"]


# --------------------------------------------------------------------------- `autoint eval`


@pytest.fixture
def random_backbones(tmp_path, monkeypatch):
    """A cache with random (but complete) AlexNet/VGG trunks: eval computes LPIPS offline."""
    monkeypatch.setenv("AUTOINT_CACHE", str(tmp_path / "cache"))
    for net in ("alex", "vgg"):
        W.save_backbone(random_trunk(net), net, W.cached_backbone_path(net), "random")


def tiny_run(root: Path, size: int) -> Path:
    scene = root / f"scene{size}"
    builtin.write_blender(scene, size, views=4, test_views=1, seed=1, n_samples=32)
    run = root / f"run{size}"
    items = [f"data.path={scene}", *TINY, "train.steps=2"]
    assert main(["train", "--run-dir", str(run), *[x for i in items for x in ("--set", i)]]) == 0
    return run


@pytest.mark.parametrize("size", [24, 32])
def test_eval_reports_lpips_or_one_note_for_small_images(random_backbones, tmp_path, size, capsys):
    run = tiny_run(tmp_path, size)
    out = tmp_path / "eval"
    assert main(["eval", str(run), "--lpips", "alex", "--out", str(out)]) == 0
    views, scenes, _ = read_metrics_json(out / "metrics.json")
    table = (out / "tables.md").read_text()
    if size < MIN_SIZE["alex"]:
        assert [v.lpips for v in views] == [None] and scenes[0].lpips is None
        assert scenes[0].lpips_note == skip_note("alex")
        assert table.count("LPIPS skipped: images under 31 px") == 1
        assert "Traceback" not in capsys.readouterr().err
    else:
        assert views[0].lpips > 0 and scenes[0].lpips == pytest.approx(views[0].lpips)
        assert "LPIPS skipped" not in table
