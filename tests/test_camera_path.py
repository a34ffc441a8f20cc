"""`autoint render RUN --camera-path FILE`: nerfstudio camera-path JSON → frames + MP4, equal to
the test-split renders where the path's poses are the test views' poses; bad files one line."""

import json
import math

import imageio.v3 as iio
import numpy as np
import pytest

from autoint_cli.cli.main import main
from autoint_cli.errors import UserError
from autoint_cli.rays.camera_path import camera_path_json, read_camera_path
from autoint_cli.runs import open_run

from .test_training import TINY


@pytest.fixture(scope="module")
def trained(written, tmp_path_factory):
    run = tmp_path_factory.mktemp("pathrun") / "run"
    items = [f"data.path={written['root'] / 'blender'}", *TINY, "train.steps=5"]
    assert main(["train", "--run-dir", str(run), *[x for i in items for x in ("--set", i)]]) == 0
    return run


def view_cameras(trained):
    """The test views' poses, vertical fov (degrees) and size, as a camera path would hold."""
    scene = open_run(trained).source.scene
    idx = scene.splits["test"]
    k = scene.intrinsics[int(idx[0])]
    assert (k.cx, k.cy) == (k.width / 2, k.height / 2) and k.focal_x == k.focal_y
    fov = math.degrees(2 * math.atan(k.height / 2 / k.focal_y))
    return scene.poses[idx], fov, k.height, k.width


def write_path(tmp_path, data, name="path.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return path


def test_camera_path_at_the_test_poses_renders_the_test_views(trained, tmp_path, capsys):
    poses, fov, height, width = view_cameras(trained)
    assert len(poses) == 2
    path = write_path(tmp_path, camera_path_json(poses, fov, height, width, fps=8))
    split, along = tmp_path / "test", tmp_path / "path"
    assert (
        main(["render", str(trained), "--split", "test", "--save-float", "--out", str(split)]) == 0
    )
    argv = ["render", str(trained), "--camera-path", str(path), "--save-float", "--out", str(along)]
    assert main(argv) == 0
    for i in range(2):
        a, b = np.load(split / f"rgb_{i:03d}.npy"), np.load(along / f"rgb_{i:03d}.npy")
        assert a.shape == b.shape == (height, width, 3)
        assert np.abs(a - b).max() <= 1e-6, i
        assert a.std() > 0  # a real image, not a constant
    stats = json.loads((along / "stats.json").read_text())
    assert stats["split"] == "path" and stats["views"] == 2
    assert (along / "video.mp4").is_file() and (along / "depth_001.png").is_file()
    assert iio.immeta(along / "video.mp4")["fps"] == pytest.approx(8)


def test_resolution_factor_and_fps_flags(trained, tmp_path):
    poses, fov, height, width = view_cameras(trained)
    data = camera_path_json(poses[:1], fov, height, width, fps=8)
    data["render_height"], data["render_width"] = 24, 40
    path = write_path(tmp_path, data)
    cases = [([], (24, 40)), (["--factor", "2"], (12, 20)), (["--resolution", "16x10"], (10, 16))]
    for flags, shape in cases:
        out = tmp_path / f"out{len(flags)}{shape[0]}"
        argv = ["render", str(trained), "--camera-path", str(path), "--out", str(out), *flags]
        assert main([*argv, "--fps", "5"]) == 0
        assert iio.imread(out / "rgb_000.png").shape[:2] == shape
        assert iio.immeta(out / "video.mp4")["fps"] == pytest.approx(5)
    # the default folder is named after the file, and the file's fps is used
    assert main(["render", str(trained), "--camera-path", str(path)]) == 0
    out = trained / "renders" / "camera-path-path"
    assert iio.immeta(out / "video.mp4")["fps"] == pytest.approx(8)


def test_reader_accepts_4x4_lists_and_seconds(tmp_path):
    pose = np.eye(4)
    pose[:3, 3] = (0.5, -1.0, 4.0)
    data = {
        "seconds": 2,
        "camera_path": [{"camera_to_world": pose.tolist(), "fov": 60}] * 6,
    }
    cp = read_camera_path(write_path(tmp_path, data))
    assert cp.poses.shape == (6, 4, 4) and cp.poses.dtype == np.float32
    assert np.array_equal(cp.poses[0], pose.astype(np.float32))
    assert cp.fps == 3 and (cp.height, cp.width) == (None, None)
    assert cp.size((30, 40)) == (30, 40)
    k = cp.intrinsics(30, 40)  # nerfstudio: (H / 2) / tan(fov / 2), centred principal point
    assert k.focal_y == pytest.approx(15 / math.tan(math.radians(30)))
    assert (k.focal_x, k.cx, k.cy) == (k.focal_y, 20.0, 15.0)
    data["camera_path"][0] = {"camera_to_world": pose.tolist(), "fov": 60, "aspect": 2.0}
    assert read_camera_path(write_path(tmp_path, data)).size((30, 40)) == (30, 60)


POSE = [float(x) for x in np.eye(4).reshape(-1)]
BAD = [
    ("{not json", r"not JSON \(.* at line 1"),
    ([1, 2], "expected an object with a camera_path list, got a list of 2"),
    (
        {"keyframes": [{"matrix": POSE}]},
        "camera_path: missing: this file holds only keyframes; export the camera path",
    ),  # fmt: skip
    ({"camera_path": []}, "camera_path: expected a non-empty list"),
    ({"camera_path": [{"fov": 50}]}, r"camera_path\[0\]\.camera_to_world: missing"),
    (
        {"camera_path": [{"camera_to_world": POSE, "fov": 50}, {"camera_to_world": POSE[:12]}]},
        r"camera_path\[1\]\.camera_to_world: expected 16 numbers \(row-major 4×4\), got 12",
    ),
    ({"camera_path": [{"camera_to_world": POSE, "fov": 0}]}, r"camera_path\[0\]\.fov: must be in"),
    ({"camera_path": [{"camera_to_world": POSE, "fov": -5}]}, r"camera_path\[0\]\.fov: must be"),
    ({"camera_path": [{"camera_to_world": POSE}]}, r"camera_path\[0\]\.fov: missing"),
    (
        {
            "camera_path": [
                {"camera_to_world": POSE[:3] + [2.0] + POSE[4:12] + [1, 2, 3, 1], "fov": 9}
            ]
        },
        r"camera_path\[0\]\.camera_to_world: bottom row is \[1, 2, 3, 1\]",
    ),
    (
        {
            "camera_path": [
                {"camera_to_world": POSE, "fov": 50},
                {"camera_to_world": POSE, "fov": 40},
            ]
        },
        r"camera_path\[1\]\.fov: 40 differs from camera_path\[0\]\.fov \(50\)",
    ),
    ({"camera_path": [{"camera_to_world": POSE, "fov": 50}], "fps": -1}, "fps: must be > 0"),
    ({"camera_path": [{"camera_to_world": POSE, "fov": 50}], "render_height": 0}, "render_height"),
    (
        {"camera_path": [{"camera_to_world": POSE, "fov": 50}], "camera_type": "fisheye"},
        "camera_type: 'fisheye': only perspective",
    ),
]


@pytest.mark.parametrize("data, message", BAD)
def test_bad_camera_path_files_are_one_line_naming_the_file_and_field(tmp_path, data, message):
    path = write_path(tmp_path, data)
    with pytest.raises(UserError, match=rf"^{path}: {message}") as e:
        read_camera_path(path)
    assert "\n" not in str(e.value)


def test_bad_camera_path_from_the_cli_exit_2_before_the_run_loads(tmp_path, capsys):
    path = write_path(tmp_path, {"camera_path": [{"camera_to_world": POSE[:9], "fov": 50}]})
    assert main(["render", str(tmp_path / "no-run"), "--camera-path", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"autoint: error: {path}: camera_path[0].camera_to_world: expected 16 numbers "
        "(row-major 4×4), got 9"
    )
    assert main(["render", str(tmp_path), "--camera-path", str(tmp_path / "nope.json")]) == 2
    assert "nope.json: camera-path file not found" in capsys.readouterr().err
    for flags in (["--resolution", "10x"], ["--factor", "0"], ["--fps", "0"]):
        ok = write_path(tmp_path, {"camera_path": [{"camera_to_world": POSE, "fov": 50}]})
        code = main(["render", str(tmp_path / "no-run"), "--camera-path", str(ok), *flags])
        err = capsys.readouterr().err
        assert code == 2 and err.startswith(f"autoint: error: {flags[0]} ") and err.count("\n") == 1
    assert main(["render", str(tmp_path), "--fps", "5"]) == 2
    assert "--fps: needs --camera-path" in capsys.readouterr().err
