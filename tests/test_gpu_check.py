"""scripts/gpu_check.sh: the plan of a dry run (no GPU needed) and the summary it prints."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]


def test_dry_run_prints_the_plan(tmp_path):
    cmd = ["bash", "scripts/gpu_check.sh", "--dry-run", "--data", "/some/lego"]
    cmd += ["--out", str(tmp_path)]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True).stdout
    cmds = [line[2:] for line in out.splitlines() if line.startswith("+ ")]
    assert any("bench_engine.py --device cuda --sizes paper" in c for c in cmds)
    trains = [c for c in cmds if " train configs/blender/lego.yaml " in c]
    assert len(trains) == 2 and all("--device cuda" in c and "data.factor=2" in c for c in trains)
    assert all("data.path=/some/lego" in c for c in trains)
    assert "field.n_sections=8" in trains[0] and "model=nerf" in trains[1]
    assert sum(" eval " in c for c in cmds) == 2 and "gpu_check_summary.py" in cmds[-1]
    assert not list(tmp_path.iterdir())  # nothing ran


def test_bad_argument_is_one_line_exit_2():
    res = subprocess.run(["bash", "scripts/gpu_check.sh", "--bogus"], cwd=ROOT,
                         capture_output=True, text=True)  # fmt: skip
    assert (
        res.returncode == 2 and res.stderr.strip() == "gpu_check: error: unknown argument --bogus"
    )


def test_summary_reads_a_run(tmp_path):
    run = tmp_path / "autoint_n8"
    (run / "checkpoints").mkdir(parents=True)
    torch.save({"model": {}, "step": 300, "train_seconds": 120.0},
               run / "checkpoints" / "step-00000300.pt")  # fmt: skip
    (run / "config.yaml").write_text("train:\n  rays_per_step: 4096\n")
    (run / "eval").mkdir()
    (run / "eval" / "metrics.json").write_text(json.dumps({"scenes": [{"psnr": 21.5}]}))
    (run / "renders" / "test").mkdir(parents=True)
    (run / "renders" / "test" / "stats.json").write_text(json.dumps({"ms_per_frame_mean": 42.0}))
    out = subprocess.run([sys.executable, "scripts/gpu_check_summary.py", str(run)], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout  # fmt: skip
    assert "| autoint_n8 | 300 | 2.50 | 10240 | 42.0 | 21.50 |" in out


def test_the_gpu_study_dry_run_prints_its_plan(tmp_path):
    cmd = ["bash", "scripts/gpu_study.sh", "--dry-run", "--data-root", "/some/data"]
    cmd += ["--out", str(tmp_path / "study")]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True).stdout
    cmds = [line[2:] for line in out.splitlines() if line.startswith("+ ")]
    study = [c for c in cmds if " reproduce samplers " in c]
    assert len(study) == 1 and "--device cuda" in study[0] and "--seeds 0 1" in study[0]
    assert "--settings lego400 fern400" in study[0] and "occupancy" in study[0]
    assert "--data-root /some/data" in study[0]
    assert any("bench_engine.py --device cuda" in c for c in cmds)
    assert not (tmp_path / "study").exists()  # nothing ran
    # the study's commands themselves: on the GPU, with a wall-clock budget, at 400 px
    argv = study[0].split()
    argv = argv[argv.index("reproduce") :] + ["--dry-run"]
    argv[argv.index("--data-root") + 1] = str(tmp_path)
    done = subprocess.run([sys.executable, "-m", "autoint_cli", *argv], cwd=ROOT,
                          capture_output=True, text=True, check=True)  # fmt: skip
    trains = done.stdout.strip().splitlines()
    assert len(trains) == 2 * 3 * 2  # scenes × samplers × seeds
    assert all("device=cuda" in t and "train.clock=wall" in t for t in trains)
    assert sum("data.factor=2" in t for t in trains) == 6
    assert sum("data.factor=8" in t for t in trains) == 6
