"""scripts/compare_lego.py: the table and target checks on hand rows; the whole script at toy
size on the built-in scene only with AUTOINT_SLOW=1 (about 30 s on 2 cores)."""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "compare_lego.py"
spec = importlib.util.spec_from_file_location("compare_lego", SCRIPT)
compare = importlib.util.module_from_spec(spec)
spec.loader.exec_module(compare)


def row(method, n, psnr, ms, evals, actual):
    return dict(
        method=method, N=n, psnr=psnr, ms_per_frame=ms, evals_per_ray=evals,
        evals_per_ray_actual=actual, train_minutes=20.0, steps=100,
    )  # fmt: skip


def test_table_and_targets():
    rows = {
        "autoint_N8": row("AutoInt", 8, 24.0, 10.0, 19, 12.5),
        "autoint_N32": row("AutoInt", 32, 27.5, 40.0, 67, 30.0),
        "nerf": row("NeRF", None, 28.0, 200.0, 256, 180.0),
    }
    lines = compare.table(rows)
    assert lines[2] == "| AutoInt | 8 | 24.00 | 10.0 | 19 | 12.5 | 20.0 | 100 | 20.0× | -4.00 |"
    assert lines[4].startswith("| NeRF | – | 28.00 | 200.0 | 256 | 180.0 |")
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


@pytest.mark.skipif(not os.environ.get("AUTOINT_SLOW"), reason="slow: set AUTOINT_SLOW=1")
def test_script_end_to_end_on_the_builtin_scene(tmp_path):
    cmd = [sys.executable, str(SCRIPT), "--scene", "builtin", "--minutes", "0.05"]
    cmd += ["--sections", "8", "--every", "4", "--parallel", "2", "--threads", "1"]
    done = subprocess.run(cmd + ["--out", str(tmp_path)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "| AutoInt | 8 |" in done.stdout and "| NeRF | – |" in done.stdout
    assert (tmp_path / "results.json").is_file() and (tmp_path / "table.md").is_file()
