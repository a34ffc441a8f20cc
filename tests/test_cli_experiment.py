"""``autoint experiment``: end to end at a toy size, configs, and one-line errors."""

from __future__ import annotations

import json

import pytest

from autoint_cli.cli.main import main
from autoint_cli.config import load_config
from autoint_cli.experiments import EXPERIMENTS, load


def test_experiment_writes_metrics_and_figure(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(
        ["experiment", "1d", "experiments/1d", "--set", "steps=30",  # a preset name
         "--set", "intervals=50", "--out", str(out), "--threads", "1"]
    )  # fmt: skip
    assert rc == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["experiment"] == "1d" and metrics["config"]["steps"] == 30
    assert metrics["stamps"]["seed"] == 0 and metrics["stamps"]["command"].startswith("autoint ")
    assert metrics["trained"]["integral_mae"] < metrics["untrained"]["integral_mae"]
    assert (out / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "steps: 30" in (out / "config.yaml").read_text()
    assert "relative RMSE" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["--set", "steps=abc"], "--set: key 'steps': expected int, got 'abc'"),
        (["--set", "hi=-5"], "--set: key 'hi': must be > lo"),
        (["--set", "activation=gelu"], "key 'activation': expected one of"),
        (["configs/nope.yaml"], "configs/nope.yaml: config file not found"),
    ],
)
def test_bad_config_exits_2_with_one_line(tmp_path, capsys, args, message):
    rc = main(["experiment", "1d", *args, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err and err.count("\n") == 1 and err.startswith("autoint: error: ")


def test_bad_yaml_file_names_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("steps: 10\nlr: [1\n")
    assert main(["experiment", "1d", str(bad)]) == 2
    assert f"{bad}:" in capsys.readouterr().err


@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_shipped_configs_equal_the_defaults(name):
    module = load(name)
    assert load_config(module.Config, f"configs/experiments/{name}.yaml", []) == module.Config()
