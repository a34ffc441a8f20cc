"""A new scene format is one loader plus one registration: a dummy format (a folder whose
``scene.marker`` names a Blender-style subfolder) is detected, configured, summarised and trained
through the CLI without touching any other file."""

from __future__ import annotations

from pathlib import Path

import pytest

from autoint_cli.cli.main import main
from autoint_cli.data import detect_format, format_names, load_scene
from autoint_cli.data.blender import load_blender
from autoint_cli.data.formats import SceneFormat, registered_format


def load_marked(root: Path, factor: int = 1, **options):
    """The dummy format's loader: ``scene.marker`` holds the name of the Blender folder."""
    return load_blender(
        root / (root / "scene.marker").read_text().strip(), factor=factor, **options
    )


MARKED = SceneFormat(
    "marked", load_marked, lambda p: (p / "scene.marker").is_file(), "scene.marker"
)


@pytest.fixture
def marked_scene(written, tmp_path):
    folder = tmp_path / "marked"
    folder.mkdir()
    (folder / "inner").symlink_to(written["root"] / "blender", target_is_directory=True)
    (folder / "scene.marker").write_text("inner\n")
    return folder


def test_a_registered_format_is_detected_and_loaded(marked_scene, written):
    assert "marked" not in format_names()
    with registered_format(MARKED):
        assert detect_format(marked_scene) == "marked"
        got = load_scene(marked_scene)
        ref = load_scene(written["root"] / "blender")
        assert got.images.shape == ref.images.shape
        assert (got.images == ref.images).all() and (got.poses == ref.poses).all()
        assert detect_format(written["root"] / "blender") == "blender"  # order kept
    assert "marked" not in format_names()


def test_options_a_format_does_not_take_are_refused(marked_scene):
    with registered_format(MARKED), pytest.raises(Exception, match="ndc cannot be set"):
        load_scene(marked_scene, ndc=True)


def test_a_registered_format_trains_through_the_cli(marked_scene, tmp_path, capsys):
    from .test_training import TINY

    sets = [f"data.path={marked_scene}", "data.format=marked", "device=cpu", *TINY, "train.steps=2"]
    args = ["train", "--run-dir", str(tmp_path / "run"), *[x for s in sets for x in ("--set", s)]]
    assert main(args) == 2  # not registered: data.format is refused by name
    assert "data.format" in capsys.readouterr().err
    with registered_format(MARKED):
        assert main(["scene-info", str(marked_scene)]) == 0
        assert "marked" in capsys.readouterr().out
        assert main(args) == 0
    assert (tmp_path / "run" / "checkpoints" / "step-00000002.pt").is_file()
