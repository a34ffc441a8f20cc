"""scripts/bench_training.py: interleaved training-step timing of config variants."""

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "bench_training.py"


def test_two_variants_give_a_table_with_ratios_to_the_first():
    tiny = ["field.width=16", "field.layers=2", "field.n_sections=4", "train.rays_per_step=32"]
    cmd = [sys.executable, str(SCRIPT), "builtin", "--rounds", "2", "--steps", "1"]
    cmd += [x for s in tiny for x in ("--set", s)]
    cmd += ["--variant", "n4", "--variant", "n8", "field.n_sections=8"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = [line for line in done.stdout.splitlines() if line.startswith("| n")]
    assert [r.split("|")[1].strip() for r in rows] == ["n4", "n8"]
    assert "1.00 (1.00–1.00)×" in rows[0]  # the first variant against itself
    assert "field.n_sections=8" in rows[1]
    ms = [float(r.split("|")[3].split()[0]) for r in rows]
    assert all(m > 0 for m in ms)


def test_no_variant_is_a_usage_error():
    done = subprocess.run([sys.executable, str(SCRIPT), "builtin"], capture_output=True, text=True)
    assert done.returncode == 2 and "--variant" in done.stderr


def test_a_bad_config_is_one_line_and_exit_2_before_any_worker(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("field: [1\n")
    cases = (
        (str(bad), [], "bad.yaml:2: invalid YAML"),
        ("builtin", ["--set", "field.width=-1"], "width"),
    )
    for config, sets, named in cases:
        cmd = [sys.executable, str(SCRIPT), config, *sets, "--variant", "a"]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert done.returncode == 2 and "Traceback" not in done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("bench_training.py: error: "), lines
        assert named in lines[0]
