"""The built-in procedural scene: fields, ground-truth integrals, reference renderer, writers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from autoint_cli.cli.main import main
from autoint_cli.data import load_scene
from autoint_cli.data.procedural import Primitive, ProceduralScene

SCENE = ProceduralScene()


def ray(origin, direction, dtype=torch.float64):
    return torch.tensor([origin], dtype=dtype), torch.tensor([direction], dtype=dtype)


def test_fields_are_valid_and_vanish_outside_the_box():
    g = torch.Generator().manual_seed(0)
    x = (torch.rand(20000, 3, generator=g) * 2 - 1) * 1.6
    sigma, color = SCENE.fields(x)
    assert sigma.shape == (20000,) and color.shape == (20000, 3)
    assert (sigma >= 0).all() and (color >= 0).all() and (color <= 1).all()
    outside = (x.abs() > 1.3).any(-1)
    assert (sigma[outside] == 0).all() and (sigma[~outside] > 1).any()
    # numpy in → numpy out, same values
    np.testing.assert_allclose(SCENE.density(x[:5].numpy()), sigma[:5].numpy(), rtol=1e-6)
    # near-opaque and translucent parts: centres of the red sphere and the yellow sphere
    centers = torch.tensor([SCENE.primitives[0].center, SCENE.primitives[3].center])
    np.testing.assert_allclose(SCENE.density(centers).numpy(), [60.0, 1.5], rtol=1e-3)


def test_optical_depth_matches_closed_forms():
    blob = ProceduralScene((Primitive("blob", (0, 0, 0), 0.5, 3.0, (0.2, 0.4, 0.9)),))
    o, d = ray((0.0, 0.0, 4.0), (0.0, 0.0, -2.0))  # unnormalised: τ is still metric
    # ∫ σ (1 − s²/R²)³ ds over [−R, R] = (32/35) σ R
    tau = blob.optical_depth(o, d, 0.0, 10.0)
    np.testing.assert_allclose(tau.numpy(), [32 / 35 * 3.0 * 0.5], rtol=1e-6)
    # off-centre ray at distance b = 0.3, chord half-length R_b = √(R² − b²):
    # σ ∫ ((R_b² − s²)/R²)³ ds over [−R_b, R_b] = σ · 32/35 · R_b⁷ / R⁶
    o2, d2 = ray((0.3, 0.0, 4.0), (0.0, 0.0, -1.0))
    rb = math.sqrt(0.25 - 0.09)
    expected = 3.0 * 32 / 35 * rb**7 / 0.5**6
    np.testing.assert_allclose(blob.optical_depth(o2, d2, 0.0, 10.0).numpy(), [expected], rtol=1e-5)
    sphere = ProceduralScene((Primitive("sphere", (0, 0, 0), 0.4, 2.0, (1, 1, 0)),), edge=0.02)
    # ∫ sigmoid((r − |s|)/w) ds = 2 w ln(1 + e^{r/w}) (the cut at r + 15 w is below 1e-6)
    exact = 2.0 * 2 * 0.02 * math.log1p(math.exp(0.4 / 0.02))
    np.testing.assert_allclose(sphere.optical_depth(o, d, 0.0, 10.0).numpy(), [exact], rtol=1e-5)
    # partial interval and transmittance
    half = blob.optical_depth(o, d, 0.0, 2.0)  # up to the centre (z = 0 at t = 2)
    np.testing.assert_allclose(half.numpy(), tau.numpy() / 2, rtol=1e-6)
    np.testing.assert_allclose(blob.transmittance(o, d, 0.0, 10.0).numpy(), np.exp(-tau.numpy()))


def test_reference_renderer_matches_analytic_alpha_and_converges():
    blob = ProceduralScene((Primitive("blob", (0, 0, 0), 0.5, 3.0, (0.2, 0.4, 0.9)),))
    o, d = ray((0.0, 0.0, 4.0), (0.0, 0.0, -1.0))
    out = blob.render_rays(o, d, 2.0, 6.0, n_samples=256, background=1.0)
    alpha = 1 - math.exp(-32 / 35 * 1.5)
    np.testing.assert_allclose(out["opacity"].numpy(), [alpha], rtol=1e-5)
    # constant colour c: C = c·α + bg·(1 − α)
    np.testing.assert_allclose(
        out["rgb"].numpy()[0], np.array([0.2, 0.4, 0.9]) * alpha + (1 - alpha), rtol=1e-5
    )
    # expected depth ∫ t T(t) σ(t) dt, by an independent dense trapezoid rule on the closed form
    t = np.linspace(3.5, 4.5, 200001)
    sig = 3.0 * np.clip(1 - (t - 4.0) ** 2 / 0.25, 0, None) ** 3
    tau = np.concatenate([[0], np.cumsum((sig[1:] + sig[:-1]) / 2 * np.diff(t))])
    depth = np.trapezoid(t * np.exp(-tau) * sig, t)
    np.testing.assert_allclose(out["depth"].numpy(), [depth], rtol=1e-5)
    assert 3.5 < depth / alpha < 4.0  # biased towards the camera by the absorption
    # the default scene: 256 samples agree with 2048 to well below one 8-bit level
    g = torch.Generator().manual_seed(1)
    o = torch.tensor([0.0, 0.0, 4.0]).expand(300, 3)
    d = torch.cat([torch.rand(300, 2, generator=g) * 0.6 - 0.3, -torch.ones(300, 1)], -1)
    a = SCENE.render_rays(o, d, 2.0, 6.0, n_samples=256)
    b = SCENE.render_rays(o, d, 2.0, 6.0, n_samples=2048)
    assert (a["rgb"] - b["rgb"]).abs().max() < 1e-3
    assert (a["opacity"] > 0.999).any() and ((a["opacity"] > 0.2) & (a["opacity"] < 0.9)).any()


def test_background_only_where_nothing_is_hit():
    o, d = ray((0.0, 0.0, 4.0), (0.0, 1.0, 0.0), torch.float32)
    out = SCENE.render_rays(o, d, 0.0, 100.0, background=0.25)
    np.testing.assert_allclose(out["rgb"].numpy(), [[0.25] * 3])
    assert out["opacity"].item() == 0.0


def test_make_scene_cli_round_trips_both_formats(tmp_path, capsys):
    out = tmp_path / "scene"
    rc = main(["make-scene", str(out), "--size", "16", "--views", "4", "--test-views", "1",
               "--samples", "48"])  # fmt: skip
    assert rc == 0
    blender = load_scene(out / "blender")
    llff = load_scene(out / "llff", factor=1)
    assert blender.images.shape == (6, 16, 16, 3) and llff.images.shape == (4, 12, 16, 3)
    assert blender.background == "white" and llff.background == "white"
    # a second run into the same folder is refused without --force
    assert main(["make-scene", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err


@pytest.mark.parametrize("fmt", ["blender", "llff", "deepvoxels"])
def test_builtin_path_generates_once_and_caches(fmt, tmp_path, monkeypatch):
    monkeypatch.setenv("AUTOINT_CACHE", str(tmp_path))
    from autoint_cli.data import builtin

    monkeypatch.setattr(builtin, "make_scene", _tiny(builtin.make_scene))
    scene = load_scene(f"builtin:{fmt}")
    assert scene.format == fmt and len(scene) > 0
    (folder,) = [p for p in tmp_path.iterdir() if p.name.startswith("builtin-")]
    mtime = folder.stat().st_mtime_ns
    load_scene(f"builtin:{fmt}")
    assert folder.stat().st_mtime_ns == mtime


def _tiny(make_scene):
    def tiny(out, formats, **kw):
        return make_scene(out, formats, size=16, views=3, test_views=1, n_samples=32)

    return tiny


def test_datasets_and_rays_do_not_import_the_engine():
    import subprocess
    import sys

    code = (
        "import sys, autoint_cli.data, autoint_cli.data.builtin, autoint_cli.rays;"
        "assert not [m for m in sys.modules if m.startswith('autoint_cli.engine')]"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
