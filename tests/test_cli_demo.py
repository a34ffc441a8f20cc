"""`autoint demo` (a shorter run of the README's demo) and the shipped configs."""

from pathlib import Path

import pytest

from autoint_cli.cli import demo
from autoint_cli.cli.main import main
from autoint_cli.config import load_config
from autoint_cli.training.config import RunConfig

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_demo_trains_renders_and_reports(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("AUTOINT_CACHE", str(tmp_path / "cache"))
    run = tmp_path / "demo"
    assert main(["demo", "--steps", "30", "--run-dir", str(run), "--device", "cpu"]) == 0
    out = capsys.readouterr().out
    assert "PSNR" in out and "network evals/ray" in out
    assert (run / "renders" / "test" / "rgb_000.png").is_file()
    assert (run / "renders" / "path" / "video.mp4").stat().st_size > 0
    assert (run / "config.yaml").is_file()


def test_demo_and_train_read_presets_by_name(written, tmp_path, monkeypatch, capsys):
    # The demo trains the builtin preset (only name and steps overridden).
    run = tmp_path / "demo"

    class Trained(Exception):
        pass

    trained = []

    def stop(run, console, config, overrides, *args):
        # the config is what this test checks; test_demo_… trains it
        trained.append(load_config(RunConfig, config, overrides))
        raise Trained  # (a run that fails before its first checkpoint leaves no folder)

    monkeypatch.setattr(demo, "train_with_progress", stop)
    preset = load_config(RunConfig, CONFIGS / "builtin.yaml", ["name=demo", "train.steps=5"])
    with pytest.raises(Trained):
        main(["demo", "--steps", "5", "--run-dir", str(run)])
    assert trained == [preset]
    # `autoint train blender/cpu` resolves the preset; `configs` lists it.
    items = [f"data.path={written['root'] / 'blender'}", "data.factor=1", "train.steps=1"]
    items += ["train.max_minutes=0", "train.threads=1", "field.width=16", "field.layers=2"]
    overrides = [x for item in items for x in ("--set", item)]
    assert main(["train", "blender/cpu", "--run-dir", str(tmp_path / "t"), *overrides]) == 0
    cfg = load_config(RunConfig, tmp_path / "t" / "config.yaml")
    assert (cfg.name, cfg.field.samples_per_section, cfg.train.lr) == ("blender_cpu", 1, 3e-3)
    assert main(["train", "blender/leggo", "--run-dir", str(tmp_path / "u")]) == 2
    assert "did you mean blender/lego" in capsys.readouterr().err
    assert main(["configs"]) == 0
    listed = capsys.readouterr().out
    assert "blender/lego_cpu" in listed and "llff/fern" in listed and "experiments/ct" in listed


RUN_CONFIGS = sorted(
    [*CONFIGS.glob("blender/*.yaml"), *CONFIGS.glob("llff/*.yaml"), CONFIGS / "builtin.yaml"]
)


@pytest.mark.parametrize("path", RUN_CONFIGS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_shipped_run_config_loads(path):
    cfg = load_config(RunConfig, path)
    assert cfg.name
