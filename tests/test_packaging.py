"""The presets ship with the package: a plain install (no checkout around) resolves them."""

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SOURCES = ["setup.py", "setup.cfg", "pyproject.toml", "README.md", "autoint_cli", "configs"]


def test_wheel_contains_the_presets_and_an_install_resolves_them(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:  # a copy, so the build leaves nothing in the checkout
        copy = shutil.copytree if (REPO / name).is_dir() else shutil.copyfile
        kw = {"ignore": shutil.ignore_patterns("__pycache__")} if copy is shutil.copytree else {}
        copy(REPO / name, src / name, **kw)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    build = [*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(tmp_path), str(src)]
    subprocess.run(build, check=True, capture_output=True, timeout=300)
    (wheel,) = tmp_path.glob("autoint-*.whl")
    shipped = {
        Path(n).relative_to("autoint_cli/presets").as_posix()
        for n in zipfile.ZipFile(wheel).namelist()
        if n.startswith("autoint_cli/presets/") and n.endswith(".yaml")
    }
    expected = {p.relative_to(REPO / "configs").as_posix() for p in REPO.glob("configs/**/*.yaml")}
    assert shipped == expected and "blender/lego.yaml" in shipped

    site = tmp_path / "site"
    install = [*pip, "install", "--no-deps", "--no-index", "--target", str(site), str(wheel)]
    subprocess.run(install, check=True, capture_output=True, timeout=300)
    probe = (
        "import autoint_cli.presets as p; from autoint_cli.training.config import RunConfig; "
        "from autoint_cli.config import load_config; "
        "cfg = load_config(RunConfig, p.resolve_config('llff/fern')); "
        "print(p.presets_root()); print(cfg.name, len(p.list_presets()))"
    )
    # Run from an empty folder with only the install on the path: no checkout to fall back on.
    out = subprocess.run(
        [sys.executable, "-I", "-c", f"import sys; sys.path.insert(0, {str(site)!r}); {probe}"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    root, summary = out.stdout.split("\n")[:2]
    assert Path(root) == site / "autoint_cli" / "presets"
    assert summary == f"llff_fern {len(expected)}"
