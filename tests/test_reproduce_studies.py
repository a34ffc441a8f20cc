"""`autoint reproduce fig6` and `autoint reproduce consistency`: the Fig. 6 table and plot from
hand rows, --replot from a saved results.json, the argument errors; the whole fig6 study at toy
size on the built-in scene only with AUTOINT_SLOW=1 (about 35 CPU-seconds)."""

import json
import os

import pytest

from autoint_cli.cli.main import main
from autoint_cli.reproduce import fig6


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


def test_plan_runs_the_most_expensive_first_and_dry_run_prints_commands(capsys, tmp_path):
    assert list(fig6.plan([2, 8])) == ["N8_sampler", "N8_uniform", "N2_sampler", "N2_uniform"]
    argv = ["reproduce", "fig6", "--dry-run", "--steps", "7", "--sections", "4"]
    assert main([*argv, "--out", str(tmp_path / "x")]) == 0
    cmds = capsys.readouterr().out.strip().splitlines()
    assert len(cmds) == 2 and "field.sampler.kind=paper" in cmds[0]
    assert all("train.steps=7" in c and "train.max_minutes=0" in c for c in cmds)
    assert all(f"--run-dir {tmp_path / 'x'}/N4_" in c for c in cmds)
    assert not (tmp_path / "x").exists()  # a dry run writes nothing


def test_replot_redraws_from_saved_results_without_training(tmp_path, capsys):
    (tmp_path / "results.json").write_text(json.dumps(rows()))
    (tmp_path / "table.md").write_text("Figure 6 (CPU): lego, 5 steps per run\n\n| … |\n")
    assert main(["reproduce", "fig6", "--replot", "--out", str(tmp_path)]) == 0
    png = tmp_path / "fig6.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    capsys.readouterr()
    assert main(["reproduce", "fig6", "--replot", "--out", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err
    assert err == f"autoint: error: {tmp_path / 'empty' / 'results.json'}: not found " \
        "(run without --replot first)\n"  # fmt: skip


def exit_code(argv: list[str]) -> int:
    """`main`'s exit status, argparse's own errors (SystemExit) included."""
    try:
        return main(argv)
    except SystemExit as e:
        return e.code


@pytest.mark.parametrize(
    "argv, says",
    [
        (["bogus"], "invalid choice: 'bogus'"),
        (["remedies", "--sections", "8", "16"], "--sections 8 16: remedies takes one N"),
        (["sampler", "--draw", "16", "4"], "--draw 16 4: the first must be ≤ the second"),
        (["sampler", "--steps", "0"], "argument --steps: 0 must be ≥ 1"),
    ],
)
def test_consistency_argument_errors_are_one_line(argv, says, capsys, tmp_path):
    assert exit_code(["reproduce", "consistency", *argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("autoint: error: ") and says in err
    assert not (tmp_path / "o").exists()


@pytest.mark.skipif(not os.environ.get("AUTOINT_SLOW"), reason="slow: set AUTOINT_SLOW=1")
def test_fig6_end_to_end_on_the_builtin_scene(tmp_path, capsys):
    argv = ["reproduce", "fig6", "--scene", "builtin", "--steps", "3", "--every", "4"]
    argv += ["--sections", "2", "4", "--parallel", "2", "--threads", "1", "--out", str(tmp_path)]
    assert main(argv) == 0
    assert "| gain of the sampler (ours) |" in capsys.readouterr().out
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results) == {"N4_sampler", "N4_uniform", "N2_sampler", "N2_uniform"}
    assert all(r["steps"] == 3 and r["train_cpu_minutes"] > 0 for r in results.values())
    assert (tmp_path / "table.md").is_file() and (tmp_path / "fig6.png").stat().st_size > 5000
