"""scripts/fig6.py: the Fig. 6 table and plot from hand rows; the whole script at toy size on the
built-in scene only with AUTOINT_SLOW=1 (about 35 CPU-seconds)."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "fig6.py"
spec = importlib.util.spec_from_file_location("fig6", SCRIPT)
fig6 = importlib.util.module_from_spec(spec)
spec.loader.exec_module(fig6)


def rows():
    out = {}
    for n, without, with_, swapped in ((2, 20.0, 20.5, 20.25), (64, 24.0, 23.9, 23.0)):
        out[fig6.run_name(n, False)] = {"N": n, "sampler": False, "psnr": without}
        out[fig6.run_name(n, True)] = {
            "N": n, "sampler": True, "psnr": with_, "psnr_uniform_posts": swapped,
        }  # fmt: skip
    return out


def test_table_in_fig6_layout_beside_the_paper(tmp_path):
    lines = fig6.table(rows(), [2, 4, 64])
    assert lines[0] == "| sections N | 2 | 4 | 64 |"
    assert lines[2] == "| without sampling network (ours) | 20.00 | – | 24.00 |"
    assert lines[3] == "| with sampling network (ours) | 20.50 | – | 23.90 |"
    assert lines[4] == "| gain of the sampler (ours) | +0.50 | – | -0.10 |"
    assert lines[5] == "| with sampler, rendered with uniform posts | 20.25 | – | 23.00 |"
    assert lines[6] == "| without sampling network (paper) | 21.48 | 22.44 | 26.58 |"
    assert lines[8] == "| gain of the sampler (paper) | +0.59 | +1.05 | +0.36 |"
    png = fig6.plot(rows(), [2, 4, 64], tmp_path / "fig6.png", "test")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_plan_runs_the_most_expensive_first_and_dry_run_prints_commands(capsys):
    assert list(fig6.plan([2, 8])) == ["N8_sampler", "N8_uniform", "N2_sampler", "N2_uniform"]
    assert fig6.main(["--dry-run", "--steps", "7", "--sections", "4", "--out", "x"]) == 0
    cmds = capsys.readouterr().out.strip().splitlines()
    assert len(cmds) == 2 and "field.use_sampler=true" in cmds[0]
    assert all("train.steps=7" in c and "train.max_minutes=0" in c for c in cmds)


@pytest.mark.skipif(not os.environ.get("AUTOINT_SLOW"), reason="slow: set AUTOINT_SLOW=1")
def test_script_end_to_end_on_the_builtin_scene(tmp_path):
    cmd = [sys.executable, str(SCRIPT), "--scene", "builtin", "--steps", "3", "--every", "4"]
    cmd += ["--sections", "2", "4", "--parallel", "2", "--threads", "1", "--out", str(tmp_path)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "| gain of the sampler (ours) |" in done.stdout
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results) == {"N4_sampler", "N4_uniform", "N2_sampler", "N2_uniform"}
    assert all(r["steps"] == 3 and r["train_cpu_minutes"] > 0 for r in results.values())
    assert (tmp_path / "table.md").is_file() and (tmp_path / "fig6.png").stat().st_size > 5000
