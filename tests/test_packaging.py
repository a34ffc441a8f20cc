"""The package ships whole: a wheel built from setup.cfg + pyproject.toml carries the presets
and the paper tables once each, and an install with no checkout around resolves and lists them."""

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PRESETS = REPO / "autoint_cli" / "presets"
SOURCES = ["setup.cfg", "pyproject.toml", "README.md", "autoint_cli"]


def test_packaging_is_two_files_and_configs_links_to_the_presets():
    assert not (REPO / "setup.py").exists() and not (REPO / "MANIFEST.in").exists()
    assert (REPO / "configs").is_symlink() and (REPO / "configs").resolve() == PRESETS
    pyproject = (REPO / "pyproject.toml").read_text()
    assert "[build-system]" in pyproject and "[project]" not in pyproject  # metadata: setup.cfg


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
    names = zipfile.ZipFile(wheel).namelist()
    assert len(names) == len(set(names))  # nothing shipped twice
    shipped = {
        Path(n).relative_to("autoint_cli/presets").as_posix()
        for n in names
        if n.startswith("autoint_cli/presets/") and n.endswith(".yaml")
    }
    expected = {p.relative_to(PRESETS).as_posix() for p in PRESETS.rglob("*.yaml")}
    assert shipped == expected and {"blender/paper.yaml", "llff/cpu.yaml"} <= shipped
    assert not [n for n in names if n.endswith(".yaml") and not n.startswith("autoint_cli/")]
    assert "autoint_cli/evaluation/paper_tables.json" in names

    site = tmp_path / "site"
    install = [*pip, "install", "--no-deps", "--no-index", "--target", str(site), str(wheel)]
    subprocess.run(install, check=True, capture_output=True, timeout=300)
    probe = (
        "import autoint_cli.presets as p; from autoint_cli.training.config import RunConfig; "
        "from autoint_cli.config import load_config; "
        "cfg = load_config(RunConfig, p.resolve_config('llff/cpu')); "  # base: blender/cpu
        "print(p.presets_root()); print(cfg.name, cfg.data.factor, cfg.field.width); "
        "from autoint_cli.cli.main import main; main(['configs'])"
    )
    # Run from an empty folder with only the install on the path: no checkout to fall back on.
    out = subprocess.run(
        [sys.executable, "-I", "-c", f"import sys; sys.path.insert(0, {str(site)!r}); {probe}"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env={"COLUMNS": "200", "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)},
    )
    assert out.returncode == 0, out.stderr
    root, summary, *table = out.stdout.split("\n")
    assert Path(root) == site / "autoint_cli" / "presets"
    assert summary == "llff_cpu 24 128"  # llff/cpu's data section over blender/cpu's networks
    rows = [line.split("│")[1:3] for line in table if line.startswith("│")]
    names = [name.strip() for name, _ in rows if name.strip()]
    assert len(names) == len(set(names))  # each preset once, its aliases beside it
    assert {"blender/paper", "blender/cpu", "llff/paper", "llff/cpu", "blender/gpu_bf16"} <= set(
        names
    )
    assert "(also blender/lego_cpu)" in names and "blender/lego_cpu" not in names
    text = " ".join(" ".join(what.split()) for _, what in rows)
    assert "each for the same budget" in text  # the whole leading comment, not its first line
