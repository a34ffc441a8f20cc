"""`autoint eval`: metric tables, paper comparison and the speed sweep on a tiny trained run."""

import csv
import json

import pytest

from autoint_cli.cli.main import main
from autoint_cli.evaluation import read_metrics_json

from .test_training import TINY


@pytest.fixture(scope="module")
def trained(written, tmp_path_factory):
    run = tmp_path_factory.mktemp("evalrun") / "run"
    overrides = [
        x
        for item in [f"data.path={written['root'] / 'blender'}", *TINY, "train.steps=5"]
        for x in ("--set", item)
    ]
    assert main(["train", "--run-dir", str(run), *overrides]) == 0
    return run


def test_eval_tables_and_files(trained, tmp_path, capsys):
    out = tmp_path / "eval"
    assert (
        main(["eval", str(trained), "--lpips", "none", "--compare", "paper", "--out", str(out)])
        == 0
    )
    views, scenes, protocol = read_metrics_json(out / "metrics.json")
    assert len(views) == 2 and len(scenes) == 1  # the fixture scene has 2 test views
    assert scenes[0].method == "AutoInt" and scenes[0].sections == 4
    assert scenes[0].lpips is None and "not computed" in scenes[0].lpips_note
    assert protocol["split"] == "test" and protocol["views"] == 2
    table = (out / "tables.md").read_text()
    assert "AutoInt N=4" in table and "NeRF (paper)" in table and "Protocol:" in table
    assert "\\begin{tabular}" in (out / "tables.tex").read_text()
    rows = list(csv.DictReader((out / "views.csv").open()))
    assert [r["view"] for r in rows] == ["r_0", "r_1"]  # named by the test images
    assert abs(sum(v.psnr for v in views) / 2 - scenes[0].psnr) < 1e-9


def test_eval_speed_sweep(trained, tmp_path):
    out = tmp_path / "speed"
    assert (
        main(
            [
                "eval",
                str(trained),
                "--speed",
                "--sections",
                "2,4,8",
                "--lpips",
                "none",
                "--out",
                str(out),
                "--no-reuse",
            ]
        )
        == 0
    )
    rows = list(csv.DictReader((out / "speed.csv").open()))
    # N=2, 8 uniform; N=4 (the trained N) with and without the sampler
    assert sorted((int(r["sections"]), r["sampler"]) for r in rows) == [
        (2, "False"),
        (4, "False"),
        (4, "True"),
        (8, "False"),
    ]
    evals = {(int(r["sections"]), r["sampler"]): float(r["evals_per_ray"]) for r in rows}
    assert evals[(2, "False")] == 2 * 3 and evals[(8, "False")] == 2 * 9
    assert evals[(4, "True")] == 2 * 5 + 1  # + the sampling network
    flops = {int(r["sections"]): float(r["flops_per_ray"]) for r in rows if r["sampler"] == "False"}
    assert flops[2] < flops[4] < flops[8]
    assert (out / "speed.png").stat().st_size > 0 and "GFLOP/s" in (out / "speed.md").read_text()


def test_eval_reuses_renders_of_the_same_checkpoint(trained, tmp_path):
    assert main(["render", str(trained), "--split", "test", "--save-float"]) == 0
    stats = json.loads((trained / "renders" / "test" / "stats.json").read_text())
    assert stats["step"] == 5 and stats["float_colours"] is True
    first = tmp_path / "a"
    assert main(["eval", str(trained), "--lpips", "none", "--out", str(first)]) == 0
    again = tmp_path / "b"
    assert main(["eval", str(trained), "--lpips", "none", "--out", str(again)]) == 0
    a, b = (
        read_metrics_json(first / "metrics.json")[1],
        read_metrics_json(again / "metrics.json")[1],
    )
    assert a[0].psnr == b[0].psnr  # both from the render's float colours


def test_eval_keeps_runs_of_the_same_method_apart(trained, written, tmp_path):
    """Two AutoInt N=4 runs on one scene (e.g. two learning rates) get a row each, named by
    their folders, instead of being averaged into one row."""
    other = tmp_path / "lr1e-2"
    sets = [f"data.path={written['root'] / 'blender'}", *TINY, "train.steps=2", "train.lr=1e-2"]
    assert main(["train", "--run-dir", str(other), *[x for s in sets for x in ("--set", s)]]) == 0
    out = tmp_path / "eval"
    assert main(["eval", str(trained), str(other), "--lpips", "none", "--out", str(out)]) == 0
    scenes = read_metrics_json(out / "metrics.json")[1]
    assert [s.method for s in scenes] == ["AutoInt [run]", "AutoInt [lr1e-2]"]
    assert scenes[0].psnr != scenes[1].psnr
    assert "AutoInt [lr1e-2] N=4" in (out / "tables.md").read_text()


def test_eval_errors(tmp_path, capsys):
    assert main(["eval", str(tmp_path)]) == 2
    assert "not a run folder" in capsys.readouterr().err
