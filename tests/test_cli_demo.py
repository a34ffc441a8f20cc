"""`autoint demo` (a shorter run of the README's demo) and the shipped configs."""

from pathlib import Path

import pytest

from autoint_cli.cli import demo
from autoint_cli.cli.main import main
from autoint_cli.config import load_config, to_dict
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


def test_builtin_config_is_the_demo():
    from_file = load_config(RunConfig, CONFIGS / "builtin.yaml")
    from_demo = load_config(RunConfig, None, demo.DEMO)
    a, b = to_dict(from_file), to_dict(from_demo)
    a.pop("name"), b.pop("name")
    assert a == b


RUN_CONFIGS = sorted(
    [*CONFIGS.glob("blender/*.yaml"), *CONFIGS.glob("llff/*.yaml"), CONFIGS / "builtin.yaml"]
)


@pytest.mark.parametrize("path", RUN_CONFIGS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_shipped_run_config_loads(path):
    cfg = load_config(RunConfig, path)
    assert cfg.name
