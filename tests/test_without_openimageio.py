"""Machines without OpenImageIO (an optional extra, ``autoint[exr]``; many GPU containers lack
it): everything but depth EXR output works, downscaling (data.factor) included, and EXR output
says what is missing in one line."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from autoint_cli.cli.main import main
from autoint_cli.data.images import downscale, load_stack
from autoint_cli.errors import UserError
from autoint_cli.fileio import has_openimageio, write_exr, write_png

BLOCK = "import sys; sys.modules['OpenImageIO'] = None  # import fails as if not installed\n"


def test_no_module_imports_openimageio_at_import_time():
    code = BLOCK + (
        "import pkgutil, importlib, autoint_cli\n"
        "for m in pkgutil.walk_packages(autoint_cli.__path__, 'autoint_cli.'):\n"
        "    importlib.import_module(m.name)\n"
        "from autoint_cli.cli.main import build_parser; build_parser()\n"
        "print('ok')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


@pytest.fixture
def no_openimageio(monkeypatch):
    monkeypatch.setitem(sys.modules, "OpenImageIO", None)
    assert not has_openimageio()


def test_train_and_render_without_openimageio(written, tmp_path, no_openimageio, capsys):
    run = tmp_path / "run"
    sets = [f"data.path={written['root'] / 'blender'}", "train.steps=2", "train.val_every=0",
            "field.width=16", "field.layers=3", "field.n_sections=4", "train.rays_per_step=64",
            "field.sampler.width=16", "field.sampler.layers=2"]  # fmt: skip
    assert main(["train", "--run-dir", str(run), *[x for s in sets for x in ("--set", s)]]) == 0
    assert main(["render", str(run), "--split", "test", "--limit", "1"]) == 0
    assert "depth EXRs skipped (OpenImageIO is not installed)" in capsys.readouterr().err
    folder = run / "renders" / "test"
    assert json.loads((folder / "stats.json").read_text())["depth_exr"] is False
    assert (folder / "depth_000.png").is_file() and not list(folder.glob("*.exr"))


def test_downscaled_images_load_without_openimageio(tmp_path, no_openimageio):
    img = np.random.default_rng(0).integers(0, 256, (8, 12, 4), dtype=np.uint8)
    write_png(tmp_path / "a.png", img)
    alpha = []
    out = load_stack([tmp_path / "a.png"], 2, 1.0, alpha=alpha)
    f = img.astype(np.float32) / 255
    want = downscale(f[..., :3] * f[..., 3:] + (1 - f[..., 3:]), 2)  # composited, then averaged
    assert out.shape == (1, 4, 6, 3) and np.allclose(out[0], want, atol=1e-6)
    assert np.allclose(alpha[0][0], f[..., 3].reshape(4, 2, 6, 2).mean(axis=(1, 3)), atol=1e-6)


def test_exr_without_openimageio_is_one_line(tmp_path, no_openimageio):
    path = tmp_path / "depth.exr"
    with pytest.raises(UserError) as e:
        write_exr(path, np.zeros((4, 4), np.float32))
    assert str(e.value) == (
        f"{path}: writing EXR needs OpenImageIO, which is not installed (pip install OpenImageIO)"
    )
    assert not path.exists()
