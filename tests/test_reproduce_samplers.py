"""`autoint reproduce samplers`: the table (means ± half-range, gains, only the N and samplers
that ran) from hand rows, the dry-run commands (equal CPU minutes, one thread, the seed), the
argument errors, and the whole study at toy size on the built-in scene (a few CPU-seconds)."""

import argparse
import json
from pathlib import Path

import pytest

from autoint_cli.cli.main import main
from autoint_cli.reproduce import samplers


def args(**kw):
    base = dict(settings=["lego"], samplers=["uniform", "grid"], sections=[8, 16], seeds=[0, 1],
                minutes=2.0, out=Path("out"), data_root=Path("data"), overrides=[])  # fmt: skip
    return argparse.Namespace(**{**base, **kw})


def row(psnr, steps=100):
    return {"N": 8, "psnr": psnr, "steps": steps, "ms_per_frame": 10.0, "evals_per_ray": 9,
            "evals_per_ray_actual": 6.0, "surface_width": 0.5}  # fmt: skip


def test_table_means_spread_gain_and_only_what_ran():
    rows = {
        "lego/N8_uniform_s0": row(20.0),
        "lego/N8_uniform_s1": row(20.4),
        "lego/N8_grid_s0": row(21.0, 90),
        "lego/N8_grid_s1": row(21.0, 110),
    }
    lines = samplers.table(args(), rows)
    assert lines[:5] == [
        "### lego",
        "",
        "| sampler | N=8 |",
        "|---|---|",
        "| uniform | 20.20 ± 0.20 |",
    ]
    assert lines[5] == "| grid | 21.00 ± 0.00 |"
    assert lines[6] == "| gain of grid | +0.80 |"  # N=16 never ran: no column
    cost = "\n".join(lines)
    assert "| grid | 8 | 100 | 10 | 9 | 6.0 | 0.50 |" in cost


def test_dry_run_commands(capsys, tmp_path):
    argv = ["reproduce", "samplers", "--dry-run", "--settings", "lego_nobox", "--sections", "8",
            "--samplers", "uniform", "paper", "--seeds", "3", "--minutes", "1.5",
            "--data-root", str(tmp_path), "--out", str(tmp_path / "x")]  # fmt: skip
    assert main(argv) == 0
    cmds = capsys.readouterr().out.strip().splitlines()
    assert len(cmds) == 2
    assert "field.sampler.kind=uniform" in cmds[0] and "field.sampler.kind=paper" in cmds[1]
    for c in cmds:
        assert "data.aabb=null" in c and "train.seed=3" in c and "train.max_minutes=1.5" in c
        assert "train.clock=cpu" in c and "train.threads=1" in c
        assert f"--data {tmp_path / 'nerf_synthetic/lego'}" in c
    assert not (tmp_path / "x").exists()
    # the grid with the view input in the colour only, beside uniform posts of the paper's layout
    argv[argv.index("paper")] = "grid-colour"
    assert main(argv) == 0
    uniform, grid = capsys.readouterr().out.strip().splitlines()
    assert "field.view_input" not in uniform
    assert "field.sampler.kind=grid" in grid and "field.view_input=colour" in grid
    assert "N8_grid-colour_s3" in grid


def test_bad_arguments(capsys, tmp_path):
    assert main(["reproduce", "samplers", "--minutes", "0", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err == "autoint: error: --minutes 0.0: must be > 0\n"
    argv = ["reproduce", "samplers", "--data-root", str(tmp_path), "--out", str(tmp_path / "o")]
    assert main(argv) == 2
    want = (
        f"autoint: error: {tmp_path / 'nerf_synthetic/lego'}: not found (see `autoint download`)\n"
    )
    assert capsys.readouterr().err == want


def test_the_study_at_toy_size(tmp_path):
    out = tmp_path / "study"
    argv = ["reproduce", "samplers", "--settings", "builtin", "--sections", "4", "--seeds", "0",
            "--samplers", "uniform", "grid", "--minutes", "0.02", "--out", str(out),
            "--set", "field.sampler.resolution=8"]  # fmt: skip
    assert main(argv) == 0
    rows = json.loads((out / "results.json").read_text())
    assert sorted(rows) == ["builtin/N4_grid_s0", "builtin/N4_uniform_s0"]
    for r in rows.values():
        assert r["N"] == 4 and r["steps"] > 0 and 0 < r["psnr"] < 60
        assert r["evals_per_ray"] == 5 and len(r["trace"]["posts"]) == samplers.TRACE_RAYS
        assert all(len(p) == 5 for p in r["trace"]["posts"])
    width = rows["builtin/N4_uniform_s0"]["surface_width"]  # None: no opaque ray yet
    assert width is None or width == pytest.approx(1.0)  # uniform posts: the uniform width
    assert "| gain of grid |" in (out / "table.md").read_text()
    for png in ("psnr.png", "posts.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
