"""A metric registered in one place appears in every output: `autoint eval`'s metrics.json,
views.csv, scenes.csv, tables.md, tables.tex and terminal tables, and the rows and tables of
`autoint reproduce compare` and `reproduce samplers` (all through `Run.evaluate`)."""

import csv
import json

import numpy as np
import pytest

from autoint_cli.cli.main import main
from autoint_cli.evaluation import read_csv, read_metrics_json
from autoint_cli.metrics import Metric, metric_names, register_metric, unregister_metric
from autoint_cli.reproduce import compare, samplers

from .test_training import TINY

PROTOCOL = "max error: the largest absolute colour difference of a view, worst view of a scene"


@pytest.fixture
def max_error():
    """The one place the dummy metric is added: its registration."""
    register_metric(
        Metric(
            "max_error",
            "max error ↓",
            higher_is_better=False,
            digits=4,
            score=lambda pred, gt, tools: float(np.abs(pred - gt).max()),
            protocol=PROTOCOL,
            aggregate=max,  # the worst view, not the mean: shows the metric's own aggregate
        )
    )
    yield
    unregister_metric("max_error")


@pytest.fixture(scope="module")
def trained(written, tmp_path_factory):
    run = tmp_path_factory.mktemp("metricrun") / "run"
    items = [f"data.path={written['root'] / 'blender'}", *TINY, "train.steps=3"]
    assert main(["train", "--run-dir", str(run), *[x for i in items for x in ("--set", i)]]) == 0
    return run


def test_the_registry_starts_with_the_papers_metrics():
    assert metric_names()[:3] == ["psnr", "ssim", "lpips"]
    assert "max_error" not in metric_names()  # the fixture's registration does not leak


def test_a_registered_metric_is_in_every_eval_output(max_error, trained, tmp_path, capsys):
    out = tmp_path / "eval"
    assert main(["eval", str(trained), "--lpips", "none", "--no-reuse", "--out", str(out)]) == 0
    views, scenes, _ = read_metrics_json(out / "metrics.json")
    per_view = [v.max_error for v in views]
    assert len(per_view) == 2 and all(0 < x <= 1 for x in per_view)
    assert scenes[0].max_error == max(per_view)  # aggregated by the metric's own rule
    assert scenes[0].max_error_std == pytest.approx(abs(per_view[0] - per_view[1]) / 2)
    doc = json.loads((out / "metrics.json").read_text())
    assert "max_error" in doc["views"][0] and "max_error_std" in doc["scenes"][0]
    view_rows = list(csv.DictReader((out / "views.csv").open()))
    assert [float(r["max_error"]) for r in view_rows] == per_view
    scene_rows = list(csv.DictReader((out / "scenes.csv").open()))
    assert float(scene_rows[0]["max_error"]) == scenes[0].max_error
    assert read_csv(out / "scenes.csv")[0].max_error == scenes[0].max_error
    markdown = (out / "tables.md").read_text()
    assert "| max error ↓ |" in markdown and f"| {scenes[0].max_error:.4f} ± " in markdown
    assert PROTOCOL in markdown
    assert "max error $\\downarrow$" in (out / "tables.tex").read_text()
    assert "max error ↓" in capsys.readouterr().out  # the rich tables on the terminal


def test_a_registered_metric_is_in_the_reproduce_rows_and_tables(max_error, trained):
    row = compare.evaluate(trained, every=1, threads=1, lpips="none")
    assert 0 < row["max_error"] <= 1 and row["psnr"] > 0
    row.update(ms_per_frame=10.0)
    head, _, line = compare.table({"autoint": row})
    assert "max error ↓" in head and f"{row['max_error']:.4f}" in line
    sampler_row = samplers.evaluate(trained, every=1)
    assert sampler_row["max_error"] == pytest.approx(row["max_error"], abs=1e-6)
