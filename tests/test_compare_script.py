"""scripts/compare.py: format → config, the table, timing ratios and target checks on hand rows;
the whole script at toy size on the built-in scene only with AUTOINT_SLOW=1 (about 1 min on 2
cores)."""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "compare.py"
spec = importlib.util.spec_from_file_location("compare", SCRIPT)
compare = importlib.util.module_from_spec(spec)
spec.loader.exec_module(compare)


def row(method, n, psnr, evals, actual):
    return dict(
        method=method, N=n, psnr=psnr, ssim=0.5, lpips=0.25, evals_per_ray=evals,
        evals_per_ray_actual=actual, train_minutes=20.0, train_cpu_minutes=10.0, steps=100,
    )  # fmt: skip


def test_table_timing_and_targets():
    rows = {
        "autoint_N8": row("AutoInt", 8, 24.0, 19, 12.5),
        "autoint_N32": row("AutoInt", 32, 27.5, 67, 30.0),
        "nerf": row("NeRF", None, 28.0, 256, 180.0),
    }
    ms = {"autoint_N8": [10.0, 12.0, 11.0], "autoint_N32": [40.0, 50.0, 40.0]}
    compare.add_timing(rows, {**ms, "nerf": [200.0, 180.0, 330.0]})
    assert rows["autoint_N8"]["ms_per_frame"] == 11.0  # the median over rounds
    assert rows["autoint_N8"]["speedup"] == 20.0  # median of 20, 15, 30 (per-round ratios)
    assert rows["autoint_N8"]["speedup_range"] == [15.0, 30.0]
    lines = compare.table(rows)
    assert lines[2] == (
        "| AutoInt | 8 | 24.00 | 0.500 | 0.250 | 11.0 | 19 | 12.5 | 100 | 10.0 / 20.0 "
        "| 20.0× [15.0–30.0] | -4.00 |"
    )
    assert lines[4].startswith("| NeRF | – | 28.00 | 0.500 | 0.250 | 200.0 | 256 | 180.0 |")
    assert compare.targets(rows) == [
        "PASS: autoint_N8 renders 20.0× faster than NeRF (target ≥ 15×)",
        "PASS: autoint_N32 renders 5.0× faster than NeRF (target ≥ 4×)",
        "PASS: autoint_N32 PSNR -0.50 dB vs NeRF (target ≥ -2 dB)",
    ]
    rows["autoint_N32"]["psnr"] = 25.0
    assert compare.targets(rows)[2].startswith("MISS")
    assert compare.methods([8, 16], True) == {
        "autoint_N8": ["field.n_sections=8"],
        "autoint_N16": ["field.n_sections=16"],
        "nerf": ["model=nerf"],
    }


def test_the_format_picks_the_config(written):
    root = written["root"]
    assert compare.scene_format(str(root / "blender")) == "blender"
    assert compare.scene_format(str(root / "llff")) == "llff"
    assert compare.scene_format("builtin") == "blender"
    for fmt in ("blender", "llff"):
        assert (SCRIPT.parents[1] / "configs" / fmt / "cpu.yaml").is_file()


def test_only_the_data_path_differs_between_scenes():
    args = compare.argparse.Namespace(
        scene="/data/ship", overrides=[], minutes=5.0, clock="cpu", threads=1
    )
    ship = compare.overrides(args, ["model=nerf"])
    args.scene = "/data/lego"
    lego = compare.overrides(args, ["model=nerf"])
    assert [a for a, b in zip(ship, lego, strict=True) if a != b] == ["data.path=/data/ship"]
    assert "train.clock=cpu" in ship and "train.max_minutes=5.0" in ship


@pytest.mark.skipif(not os.environ.get("AUTOINT_SLOW"), reason="slow: set AUTOINT_SLOW=1")
def test_script_end_to_end_on_the_builtin_scene(tmp_path):
    cmd = [sys.executable, str(SCRIPT), "builtin", "--minutes", "0.05", "--sections", "8"]
    cmd += ["--every", "4", "--parallel", "2", "--rounds", "2", "--lpips", "none"]
    done = subprocess.run(cmd + ["--out", str(tmp_path)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "| AutoInt | 8 |" in done.stdout and "| NeRF | – |" in done.stdout
    assert "0.05 cpu min of training per method" in done.stdout
    assert (tmp_path / "results.json").is_file() and (tmp_path / "table.md").is_file()
