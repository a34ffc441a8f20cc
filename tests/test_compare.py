"""autoint compare: format → preset, the table, timing ratios and target checks on hand rows; the
whole command at toy size on the built-in scene only with AUTOINT_SLOW=1 (about 1 min on 2
cores)."""

import json
import os

import pytest

from autoint_cli.cli.main import main
from autoint_cli.config import load_config
from autoint_cli.presets import resolve_config
from autoint_cli.reproduce import compare
from autoint_cli.training.config import RunConfig


def row(method, n, psnr, evals, actual):
    return dict(
        method=method, N=n, psnr=psnr, ssim=0.5, lpips=0.25, evals_per_ray=evals,
        evals_per_ray_actual=actual, train_minutes=20.0, train_cpu_minutes=10.0, steps=100,
    )  # fmt: skip


def test_table_timing_and_targets():
    rows = {
        "autoint8": row("AutoInt", 8, 24.0, 19, 12.5),
        "autoint32": row("AutoInt", 32, 27.5, 67, 30.0),
        "nerf": row("NeRF", None, 28.0, 256, 180.0),
    }
    ms = {"autoint8": [10.0, 12.0, 11.0], "autoint32": [40.0, 50.0, 40.0]}
    compare.add_timing(rows, {**ms, "nerf": [200.0, 180.0, 330.0]})
    assert rows["autoint8"]["ms_per_frame"] == 11.0  # the median over rounds
    assert rows["autoint8"]["speedup_nerf"] == 20.0  # median of 20, 15, 30 (per-round ratios)
    assert rows["autoint8"]["speedup_nerf_range"] == [15.0, 30.0]
    lines = compare.table(rows)
    assert lines[2] == (
        "| AutoInt | 8 | 24.00 | 0.500 | 0.250 | 11.0 | 19 | 12.5 | 100 | 10.0 / 20.0 "
        "| 20.0× [15.0–30.0] | -4.00 | ★ |"
    )
    assert lines[3].endswith("| 5.0× [3.6–8.2] | -0.50 | ★ |")  # between the other two
    assert lines[4].startswith("| NeRF | – | 28.00 | 0.500 | 0.250 | 200.0 | 256 | 180.0 |")
    assert compare.targets(rows) == [
        "PASS: autoint8 renders 20.0× faster than NeRF (target ≥ 15×)",
        "PASS: autoint32 renders 5.0× faster than NeRF (target ≥ 4×)",
        "PASS: autoint32 PSNR -0.50 dB vs NeRF (target ≥ -2 dB)",
    ]
    rows["autoint32"]["psnr"] = 25.0
    assert compare.targets(rows)[2].startswith("MISS")
    # the reproduce table's methods: the same names and --set items as `autoint reproduce`,
    # then NeRF with the occupancy grid
    assert compare.methods([8, 16]) == {
        "autoint8": ("model=autoint", "field.n_sections=8"),
        "autoint16": ("model=autoint", "field.n_sections=16"),
        "nerf": ("model=nerf",),
        "nerf-occ": ("model=nerf", "nerf.sampler.kind=occupancy"),
    }


def test_the_frontier_against_both_nerf_rows():
    rows = {
        "autoint8_uniform": row("AutoInt (uniform posts)", 8, 24.0, 9, 9.0),
        "autoint8_occupancy": row("AutoInt (occupancy posts)", 8, 25.0, 9, 4.0),
        "nerf": row("NeRF (coarse + fine)", None, 24.5, 256, 256.0),
        "nerf-occ": row("NeRF + occupancy grid", None, 24.8, 129, 40.0),
    }
    ms = {"autoint8_uniform": [10.0] * 3, "autoint8_occupancy": [6.0] * 3}
    compare.add_timing(rows, {**ms, "nerf": [600.0] * 3, "nerf-occ": [30.0] * 3})
    assert rows["autoint8_occupancy"]["speedup_nerf-occ"] == 5.0
    lines = compare.table(rows)
    assert "× vs NeRF [min–max] | ΔPSNR vs NeRF | × vs NeRF+occ [min–max] |" in lines[0]
    assert lines[3] == (
        "| AutoInt (occupancy posts) | 8 | 25.00 | 0.500 | 0.250 | 6.0 | 9 | 4.0 | 100 "
        "| 10.0 / 20.0 | 100.0× [100.0–100.0] | +0.50 | 5.0× [5.0–5.0] | +0.20 | ★ |"
    )
    assert compare.front(rows) == ["autoint8_occupancy"]  # faster and better than the rest
    assert compare.targets(rows)[-2:] == [
        "PASS: NeRF + occupancy grid +0.30 dB vs NeRF with 0.16 of its actual evaluations per "
        "ray (target ≥ +0, ≤ 0.25)",
        "PASS: autoint8_occupancy (25.00 dB) renders 5.0× faster than NeRF + occupancy grid "
        "(target ≥ 3×)",
    ]
    rows["autoint8_occupancy"]["psnr"] = 24.0
    assert compare.targets(rows)[-1] == (
        "MISS: no AutoInt row reaches NeRF + occupancy grid's 24.80 dB (best: "
        "autoint8_uniform, -0.80 dB, 3.0× its speed)"
    )
    assert compare.method_label("nerf-occ", "NeRF") == "NeRF + occupancy grid"
    assert compare.method_label("autoint8_uniform", "AutoInt") == "AutoInt (uniform posts)"
    got = compare.methods([8], samplers=("paper", "occupancy"))
    assert list(got) == ["autoint8_paper", "autoint8_occupancy", "nerf", "nerf-occ"]
    assert compare.views_every(200) == 25 and compare.views_every(3) == 1


def test_a_second_seed_needs_only_the_occupancy_row():
    """``--baselines nerf-occ``: no vanilla NeRF row; the frontier's target is still checked
    against NeRF + occupancy grid (the peer-faithful one needs both rows and is left out)."""
    assert list(compare.methods([8], ("nerf-occ",), samplers=("uniform",))) == [
        "autoint8_uniform",
        "nerf-occ",
    ]
    assert list(compare.methods([8], ())) == ["autoint8"]
    rows = {
        "autoint8_uniform": row("AutoInt (uniform posts)", 8, 25.0, 9, 9.0),
        "nerf-occ": row("NeRF + occupancy grid", None, 24.8, 129, 40.0),
    }
    compare.add_timing(rows, {"autoint8_uniform": [10.0, 8.0, 12.0], "nerf-occ": [30.0] * 3})
    assert rows["autoint8_uniform"]["speedup_nerf-occ"] == 3.0
    assert "ΔPSNR vs NeRF |" not in compare.table(rows)[0]
    assert compare.targets(rows) == [
        "PASS: autoint8_uniform (25.00 dB) renders 3.0× faster than NeRF + occupancy grid "
        "(target ≥ 3×)"
    ]


def test_also_adds_autoint_with_another_sampler(capsys):
    """``--also grid@8``: AutoInt N=8 with the grid sampler beside the preset's N=8, before NeRF."""
    got = compare.methods([8, 16], also=(compare.parse_also("grid@8"),))
    assert list(got) == ["autoint8", "autoint16", "autoint8_grid", "nerf", "nerf-occ"]
    assert got["autoint8_grid"] == (
        "model=autoint",
        "field.n_sections=8",
        "field.sampler.kind=grid",
    )
    assert compare.parse_also("uniform@16") == ("uniform", 16)
    assert compare.parse_also("grid-colour@8") == ("grid-colour", 8)
    assert compare.also_label("AutoInt", "grid") == "AutoInt (grid posts)"
    want = "AutoInt (grid posts, view input to the colour only)"
    assert compare.also_label("AutoInt", "grid-colour") == want
    for bad in ("grid", "grid@0", "grid@x", "bogus@8"):
        assert main(["compare", "builtin", "--also", bad]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"autoint: error: --also {bad}: expected SAMPLER@N")
        assert "\n" not in err


def test_the_format_picks_the_preset(written):
    root = written["root"]
    assert compare.scene_format(str(root / "blender")) == "blender"
    assert compare.scene_format(str(root / "llff")) == "llff"
    assert compare.scene_format("builtin") == "blender"
    for preset in compare.CPU_PRESETS.values():
        assert resolve_config(preset).is_file()
    # the built-in scene's preset: blender/cpu with tiny networks, no view input
    small = load_config(RunConfig, resolve_config("blender/builtin_cpu"), ["model=nerf"])
    cpu = load_config(RunConfig, resolve_config("blender/cpu"), ["model=nerf"])
    assert (small.nerf.width, small.nerf.direction_bands, small.data.aabb) == (64, -1, "scene")
    assert (small.train.clock, small.train.max_minutes) == (cpu.train.clock, 30)


def test_only_the_data_path_differs_between_scenes():
    s = compare.Settings(minutes=5.0)
    ship = compare.overrides("/data/ship", s, ["model=nerf"])
    lego = compare.overrides("/data/lego", s, ["model=nerf"])
    assert [a for a, b in zip(ship, lego, strict=True) if a != b] == ["data.path=/data/ship"]
    assert "train.clock=cpu" in ship and "train.max_minutes=5.0" in ship


def test_bad_input_is_one_line(capsys):
    assert main(["compare"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "autoint: error: SCENE: give at least one scene folder, or builtin"
    ]
    assert main(["compare", "builtin", "--every", "-1"]) == 2
    assert capsys.readouterr().err.strip() == (
        "autoint: error: --every -1: must be ≥ 0 (0: at least 8 views)"
    )


@pytest.mark.skipif(not os.environ.get("AUTOINT_SLOW"), reason="slow: set AUTOINT_SLOW=1")
def test_command_end_to_end_on_the_builtin_scene(tmp_path, capsys):
    args = ["compare", "builtin", "--minutes", "0.05", "--sections", "8", "--every", "4"]
    args += ["--also", "uniform@8"]
    args += ["--parallel", "2", "--rounds", "2", "--lpips", "none", "--out", str(tmp_path)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "| AutoInt | 8 |" in out and "| NeRF (coarse + fine) | – |" in out
    assert "| AutoInt (uniform posts) | 8 |" in out and "| NeRF + occupancy grid | – |" in out
    assert "0.05 cpu min of training per method" in out and "Time to quality" in out
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results) == {"autoint8", "autoint8_uniform", "nerf", "nerf-occ"}
    assert results["nerf"]["ms_per_frame"] > 0
    assert len(results["nerf"]["curve"]) >= 2  # snapshots, then the end
    assert (tmp_path / "frontier.png").is_file() and (tmp_path / "curves.png").is_file()
    assert (tmp_path / "table.md").read_text().startswith("Comparison: builtin (blender, 48x48")


def test_merge_two_seeds_of_one_scene(tmp_path, capsys):
    """``compare --merge``: one table per scene over the seeds (mean [min–max]), the frontier's
    target per output, and across seeds only a method that reaches the occupancy row in both."""
    psnrs = {0: (25.0, 24.9, 24.8), 1: (24.0, 24.9, 24.6)}  # uniform, paper, NeRF + occ
    for seed, (uniform, paper, occ) in psnrs.items():
        out = tmp_path / f"lego_s{seed}"
        rows = {
            "autoint8_uniform": row("AutoInt (uniform posts)", 8, uniform, 9, 9.0),
            "autoint8_paper": row("AutoInt (paper posts)", 8, paper, 10, 9.5),
            "nerf-occ": row("NeRF + occupancy grid", None, occ, 129, 40.0),
        }
        ms = {"autoint8_uniform": [10.0] * 3, "autoint8_paper": [7.5] * 3}
        compare.add_timing(rows, {**ms, "nerf-occ": [30.0] * 3})
        for name in rows:
            (out / name).mkdir(parents=True)
            (out / name / "config.yaml").write_text(f"train:\n  seed: {seed}\n")
        (out / "results.json").write_text(json.dumps(rows))
        (out / "table.md").write_text("Comparison: lego (blender, 100x100, blender/cpu), …\n")
    assert main(["compare", "--merge", str(tmp_path / "lego_s0"), str(tmp_path / "lego_s1")]) == 0
    text = capsys.readouterr().out
    assert text.startswith("## lego\n")
    assert "| AutoInt (uniform posts) | 8 | 0, 1 | 24.50 [24.00–25.00] |" in text
    assert text.rstrip().endswith(  # uniform misses seed 1; paper reaches both, 4× faster
        "- across seeds: PASS: autoint8_paper reaches NeRF + occupancy grid's PSNR in all 2 "
        "seed(s), at least 4.0× faster (target ≥ 3×)"
    )
    assert "- lego_s1: PASS: autoint8_paper (24.90 dB) renders 4.0× faster" in text
    assert main(["compare", "--merge", str(tmp_path)]) == 2  # not a compare output


def test_curves_are_told_apart_by_n_and_scores_are_reused(tmp_path):
    """Two AutoInt rows of one posts label at different N keep two curves; a row scored after
    the run's latest checkpoint with the same request is reused, else rendered again."""
    rows = {
        "autoint8_uniform": {**row("AutoInt (uniform posts)", 8, 24.0, 9, 9.0),
                             "curve": [[60.0, 20.0], [120.0, 24.0]]},
        "autoint16_uniform": {**row("AutoInt (uniform posts)", 16, 23.0, 17, 17.0),
                              "curve": [[60.0, 19.0], [120.0, 23.0]]},
    }  # fmt: skip
    assert list(compare.curves(rows)) == [
        "AutoInt (uniform posts) N=8",
        "AutoInt (uniform posts) N=16",
    ]
    lines = compare.time_to_quality(rows)
    assert lines[2] == "| AutoInt (uniform posts) N=8 | 2.0 min | 1.8 min |"  # 23 dB: 105 s
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "step-00000010.pt").write_bytes(b"")
    s = compare.Settings()
    wanted = compare.request(s.every, s.lpips, s.device)
    assert not compare.scored(run, wanted)  # nothing scored yet
    row_at = {"request": wanted, "checkpoint": "step-00000010.pt", "psnr": 20.0}
    (run / "compare_row.json").write_text(json.dumps(row_at))
    assert compare.scored(run, wanted)
    (run / "checkpoints" / "step-00000010.pt").write_bytes(b"x")  # a spent run saved again
    assert compare.scored(run, wanted)
    assert not compare.scored(run, {**wanted, "every": 2})  # another view subset
    (run / "checkpoints" / "step-00000020.pt").write_bytes(b"")  # trained on since
    assert not compare.scored(run, wanted)
