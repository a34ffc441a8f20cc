"""Paths taken from files and settings stay inside their folder: a Blender ``file_path``
inside the scene folder, a run ``name`` inside ``runs/``. Each refusal: exit 2, one
``autoint: error:`` line naming the file (or key) and the problem, no traceback, and the scene
and run folders byte-identical afterwards."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from autoint_cli.cli.main import main
from autoint_cli.data import load_scene
from autoint_cli.errors import UserError
from autoint_cli.training.run import default_run_dir

from .test_bad_inputs import assert_one_error, snapshot, tiny_args


def point_frame_at(scene: Path, file_path: str, split: str = "train", frame: int = 1) -> Path:
    js = scene / f"transforms_{split}.json"
    meta = json.loads(js.read_text())
    meta["frames"][frame]["file_path"] = file_path
    js.write_text(json.dumps(meta))
    return js


@pytest.mark.parametrize("kind", ["dotdot", "absolute", "absolute-no-suffix", "deep-dotdot"])
def test_blender_file_path_outside_the_scene_is_refused(kind, scene_copy, tmp_path, capsys):
    scene = scene_copy("blender")
    outside = tmp_path / "outside.png"  # a real image, beside the scene folder
    shutil.copy(next((scene / "train").glob("*.png")), outside)
    file_path = {
        "dotdot": "../outside.png",
        "absolute": str(outside),
        "absolute-no-suffix": str(outside.with_suffix("")),  # NeRF appends ".png"
        "deep-dotdot": "./train/../../outside",
    }[kind]
    js = point_frame_at(scene, file_path)
    with pytest.raises(UserError, match="outside the scene folder") as e:
        load_scene(scene, factor=1)
    assert str(js) in str(e.value) and "frame 1" in str(e.value)
    before, run = snapshot(scene), tmp_path / "run"
    assert main(["train", "--run-dir", str(run), *tiny_args(scene)]) == 2
    assert_one_error(capsys.readouterr().err, str(js), "frame 1", repr(file_path))
    assert snapshot(scene) == before
    assert not run.exists()  # the run folder this call made is gone again


def test_blender_file_path_that_stays_inside_is_fine(scene_copy):
    scene = scene_copy("blender")
    stem = sorted((scene / "train").glob("*.png"))[0].stem
    point_frame_at(scene, f"./train/../train/{stem}")  # climbs, but never out of the scene
    assert load_scene(scene, factor=1).images.shape[0] > 0


@pytest.mark.parametrize("name", ["../../x", "a/b", "/abs/run", "..", ""])
def test_run_name_must_be_a_plain_folder_name(name, written, tmp_path, monkeypatch, capsys):
    work = tmp_path / "work" / "deeper"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    scene = written["root"] / "blender"
    before = snapshot(tmp_path)
    assert main(["train", *tiny_args(scene, f"name={name}")]) == 2
    line = assert_one_error(capsys.readouterr().err, "name", "plain folder name", "--run-dir")
    assert repr(name) in line
    assert snapshot(tmp_path) == before
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["deeper", "work"]  # no folder either


def test_plain_run_name_goes_under_runs():
    assert default_run_dir("blender_lego") == Path("runs") / "blender_lego"
    with pytest.raises(UserError, match="--run-dir"):
        default_run_dir("runs/../../etc")
