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
    assert rows["autoint8"]["speedup"] == 20.0  # median of 20, 15, 30 (per-round ratios)
    assert rows["autoint8"]["speedup_range"] == [15.0, 30.0]
    lines = compare.table(rows)
    assert lines[2] == (
        "| AutoInt | 8 | 24.00 | 0.500 | 0.250 | 11.0 | 19 | 12.5 | 100 | 10.0 / 20.0 "
        "| 20.0× [15.0–30.0] | -4.00 |"
    )
    assert lines[4].startswith("| NeRF | – | 28.00 | 0.500 | 0.250 | 200.0 | 256 | 180.0 |")
    assert compare.targets(rows) == [
        "PASS: autoint8 renders 20.0× faster than NeRF (target ≥ 15×)",
        "PASS: autoint32 renders 5.0× faster than NeRF (target ≥ 4×)",
        "PASS: autoint32 PSNR -0.50 dB vs NeRF (target ≥ -2 dB)",
    ]
    rows["autoint32"]["psnr"] = 25.0
    assert compare.targets(rows)[2].startswith("MISS")
    # the reproduce table's methods: the same names and --set items as `autoint reproduce`
    assert compare.methods([8, 16], True) == {
        "autoint8": ("model=autoint", "field.n_sections=8"),
        "autoint16": ("model=autoint", "field.n_sections=16"),
        "nerf": ("model=nerf",),
    }


def test_also_adds_autoint_with_another_sampler(capsys):
    """``--also grid@8``: AutoInt N=8 with the grid sampler beside the preset's N=8, before NeRF."""
    got = compare.methods([8, 16], True, (compare.parse_also("grid@8"),))
    assert list(got) == ["autoint8", "autoint16", "autoint8_grid", "nerf"]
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
    assert main(["compare", "builtin", "--every", "0"]) == 2
    assert capsys.readouterr().err.strip() == "autoint: error: --every 0: must be > 0"


@pytest.mark.skipif(not os.environ.get("AUTOINT_SLOW"), reason="slow: set AUTOINT_SLOW=1")
def test_command_end_to_end_on_the_builtin_scene(tmp_path, capsys):
    args = ["compare", "builtin", "--minutes", "0.05", "--sections", "8", "--every", "4"]
    args += ["--also", "uniform@8"]
    args += ["--parallel", "2", "--rounds", "2", "--lpips", "none", "--out", str(tmp_path)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "| AutoInt | 8 |" in out and "| NeRF | – |" in out
    assert "| AutoInt (uniform posts) | 8 |" in out
    assert "0.05 cpu min of training per method" in out
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results) == {"autoint8", "autoint8_uniform", "nerf"}
    assert results["nerf"]["ms_per_frame"] > 0
    assert (tmp_path / "table.md").read_text().startswith("Comparison: builtin (blender, 48x48")
