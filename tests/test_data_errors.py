"""Every bad dataset input gives one line naming the file and the problem (no traceback)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from autoint_cli.cli.main import main
from autoint_cli.data import load_scene
from autoint_cli.errors import UserError
from autoint_cli.fileio import write_png


def fails(path, *words, **kwargs):
    """Load ``path`` expecting a UserError; check it is one line naming the file and ``words``."""
    with pytest.raises(UserError) as info:
        load_scene(path, **kwargs)
    msg = str(info.value)
    assert "\n" not in msg, msg
    for w in words:
        assert str(w) in msg, f"{w!r} not in {msg!r}"
    return msg


def edit_json(path, fn):
    meta = json.loads(path.read_text())
    fn(meta)
    path.write_text(json.dumps(meta))


def test_missing_dataset_folder(tmp_path):
    fails(tmp_path / "nope", tmp_path / "nope", "dataset folder not found")
    fails(tmp_path / "nope", "nope", "not found", format="llff")
    empty = tmp_path / "empty"
    empty.mkdir()
    fails(empty, empty, "not a recognised scene")


def test_missing_split_json(scene_copy):
    root = scene_copy("blender")
    (root / "transforms_val.json").unlink()
    fails(root, root / "transforms_val.json", "split file not found", format="blender")


def test_invalid_json(scene_copy):
    root = scene_copy("blender")
    (root / "transforms_test.json").write_text('{"camera_angle_x": 0.7, "frames": [')
    fails(root, root / "transforms_test.json", "not valid JSON", "line 1")


def test_json_without_frames_or_camera_angle(scene_copy):
    root = scene_copy("blender")
    js = root / "transforms_train.json"
    edit_json(js, lambda m: m.pop("frames"))
    fails(root, js, "'frames'")
    edit_json(js, lambda m: m.update(frames=[{"file_path": "./train/r_0"}]))
    edit_json(js, lambda m: m.pop("camera_angle_x"))
    fails(root, js, "camera_angle_x")


def test_frame_image_missing(scene_copy):
    root = scene_copy("blender")
    (root / "train" / "r_3.png").unlink()
    fails(root, root / "train" / "r_3.png", "image file not found", "frame 3")


def test_unreadable_and_truncated_images(scene_copy):
    root = scene_copy("blender")
    (root / "val" / "r_1.png").write_bytes(b"this is not a png")
    fails(root, root / "val" / "r_1.png", "cannot read image")
    root = scene_copy("llff")
    png = root / "images" / "image004.png"
    png.write_bytes(png.read_bytes()[: len(png.read_bytes()) // 2])
    fails(root, png, "cannot read image", factor=1)


def test_inconsistent_image_sizes(scene_copy):
    root = scene_copy("blender")
    write_png(root / "test" / "r_0.png", np.zeros((16, 16, 4)))
    fails(root, root / "test" / "r_0.png", "16x16", "differs", "r_0.png")


def test_non_finite_poses(scene_copy):
    root = scene_copy("blender")
    js = root / "transforms_train.json"
    edit_json(js, lambda m: m["frames"][2]["transform_matrix"][1].__setitem__(3, float("nan")))
    fails(root, js, "frame 2", "not finite")
    root = scene_copy("llff")
    arr = np.load(root / "poses_bounds.npy")
    arr[5, 3] = np.inf
    np.save(root / "poses_bounds.npy", arr)
    fails(root, root / "poses_bounds.npy", "not finite")
    root = scene_copy("deepvoxels")
    (root / "pose" / "000002.txt").write_text(" ".join(["nan"] * 16))
    fails(root, root / "pose" / "000002.txt", "not finite")


def test_poses_bounds_wrong_shape(scene_copy):
    root = scene_copy("llff")
    np.save(root / "poses_bounds.npy", np.zeros((10, 15)))
    fails(root, root / "poses_bounds.npy", "shape (10, 15)", "17")


def test_image_count_differs_from_pose_count(scene_copy):
    root = scene_copy("llff")
    (root / "images" / "image009.png").unlink()
    fails(root, root / "images", "9 images", "10 poses", factor=1)
    root = scene_copy("deepvoxels")
    (root / "rgb" / "000001.png").unlink()
    fails(root, root / "rgb", "5 images", "6 pose files")


def test_factor_does_not_divide(scene_copy, written):
    fails(written["root"] / "blender", "r_0.png", "factor 3 does not divide", "32x32", factor=3)
    fails(written["root"] / "llff", "image000.png", "factor 5 does not divide", factor=5)
    fails(written["root"] / "blender", "positive integer", factor=0)


def test_cli_reports_one_line_and_exit_2(scene_copy, capsys):
    root = scene_copy("llff")
    np.save(root / "poses_bounds.npy", np.zeros((3, 17, 1)))
    rc = main(["scene-info", str(root)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("autoint: error: ") and err.count("\n") == 1
    assert "poses_bounds.npy" in err and "expected [n_images, 17]" in err
    assert "Traceback" not in err
    assert main(["scene-info", str(root.parent / "missing")]) == 2
    assert "dataset folder not found" in capsys.readouterr().err


def test_cli_scene_info_prints_summary(written, capsys):
    assert main(["scene-info", str(written["root"] / "llff"), "--factor", "2"]) == 0
    out = capsys.readouterr().out
    assert "10 × 12×16×3" in out and "train 8" in out


def test_unknown_builtin_format_is_one_error_naming_every_format():
    from autoint_cli.config import load_config
    from autoint_cli.training.config import RunConfig
    from autoint_cli.training.run import scene_source

    message = r"^builtin:exr: unknown built-in format 'exr' \(blender, llff, deepvoxels\)$"
    with pytest.raises(UserError, match=message):
        load_scene("builtin:exr")
    with pytest.raises(UserError, match=message):
        scene_source(load_config(RunConfig, None, ["data.path=builtin:exr"]))
