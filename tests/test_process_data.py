"""`autoint process-data` and single-file transforms.json scenes, on scenes the tests render.

The COLMAP model of a rendered scene is written from its known cameras (pycolmap's
Reconstruction API) and converted with ``--colmap-model``: the poses that come out must be the
known ones. Bad inputs must give one ``autoint: error:`` line, exit 2 and no OUT.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from autoint_cli.cli.main import main
from autoint_cli.data import load_scene
from autoint_cli.data.builtin import write_llff
from autoint_cli.data.colmap import umeyama
from autoint_cli.errors import UserError

try:
    import pycolmap
except ImportError:  # the capture extra; the transforms.json tests run without it
    pycolmap = None
needs_pycolmap = pytest.mark.skipif(
    pycolmap is None, reason='pycolmap not installed (pip install "autoint[capture]")'
)

GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])


def llff_c2w(rows: np.ndarray) -> np.ndarray:
    """poses_bounds rows [n, 17] → OpenGL camera-to-world [n, 4, 4] (file's world frame)."""
    m = rows[:, :15].reshape(-1, 3, 5)
    out = np.tile(np.eye(4), (len(m), 1, 1))
    out[:, :3, 0], out[:, :3, 1], out[:, :3, 2] = m[:, :, 1], -m[:, :, 0], m[:, :, 2]
    out[:, :3, 3] = m[:, :, 3]
    return out


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """The built-in scene as LLFF images (64×48, 12 forward-facing views) with known cameras."""
    root = tmp_path_factory.mktemp("scene")
    written = write_llff(root, size=64, views=12, n_samples=48, factors=())
    return root, written


def colmap_model(folder: Path, written, keep=None, seed=0) -> np.ndarray:
    """Write a COLMAP model of ``written``'s cameras (PINHOLE) with random points of the scene's
    box seen by every view they project into; ``keep`` (indices) registers only those views.
    Returns the points [m, 3]."""
    k = written.intrinsics
    rec = pycolmap.Reconstruction()
    cam = pycolmap.Camera(
        model="PINHOLE", width=k.width, height=k.height, params=[k.focal_x, k.focal_y, k.cx, k.cy]
    )
    cam.camera_id = 1
    rec.add_camera_with_trivial_rig(cam)
    pts = np.random.default_rng(seed).uniform(-0.8, 0.8, (200, 3))
    views = range(len(written.files)) if keep is None else keep
    tracks: list[list[tuple[int, int]]] = [[] for _ in pts]
    for i in views:
        w2c = np.linalg.inv(written.poses[i] @ GL_TO_CV)  # OpenCV world-to-camera
        cam_pts = pts @ w2c[:3, :3].T + w2c[:3, 3]
        uv = cam_pts[:, :2] / cam_pts[:, 2:] * [k.focal_x, k.focal_y] + [k.cx, k.cy]
        seen = np.flatnonzero(
            (cam_pts[:, 2] > 0) & (uv >= 0).all(1) & (uv < [k.width, k.height]).all(1)
        )
        image = pycolmap.Image(
            name=written.files[i].name, keypoints=uv[seen], camera_id=1, image_id=i + 1
        )
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(w2c[:3]))
        for j, p in enumerate(seen):
            tracks[p].append((i + 1, j))
    for p, track in zip(pts, tracks, strict=True):
        if len(track) >= 2:
            elems = [pycolmap.TrackElement(image_id, idx) for image_id, idx in track]
            rec.add_point3D(p, pycolmap.Track(elems))
    folder.mkdir(parents=True, exist_ok=True)
    rec.write(str(folder))
    return pts


def run_cli(*args: str) -> int:
    return main(["process-data", *map(str, args)])


def assert_failed(capsys, out: Path, *words: str) -> None:
    lines = capsys.readouterr().err.strip().splitlines()  # progress lines, then the error
    errors = [line for line in lines if line.startswith("autoint: error: ")]
    assert len(errors) == 1 and lines[-1] == errors[0], lines
    assert not any("Traceback" in line for line in lines)
    for w in words:
        assert w in errors[0], errors[0]
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.partial")]


@needs_pycolmap
def test_colmap_model_gives_the_known_cameras(rendered, tmp_path, capsys):
    root, written = rendered
    pts = colmap_model(tmp_path / "sparse", written)
    out = tmp_path / "out"
    assert (
        run_cli(root / "images", out, "--colmap-model", tmp_path / "sparse", "--downscale", "2")
        == 0
    )
    # LLFF: COLMAP's world frame is the known one, so the poses must match without alignment.
    rows = np.load(out / "poses_bounds.npy")
    assert rows.shape == (12, 17)
    np.testing.assert_allclose(llff_c2w(rows), written.poses, atol=1e-6)
    k = written.intrinsics
    assert rows[0, 14] == pytest.approx(k.focal_x) and tuple(rows[0, [4, 9]]) == (48, 64)
    # bounds: the 0.1 / 99.9 percentiles of the depths of the points each view sees
    w2c = np.linalg.inv(written.poses[0] @ GL_TO_CV)
    depth = (pts @ w2c[:3, :3].T + w2c[:3, 3])[:, 2]
    assert depth.min() * 0.99 <= rows[0, 15] < rows[0, 16] <= depth.max() * 1.01
    # the LLFF folder loads, with its downscale folder
    scene = load_scene(out, factor=2)
    assert scene.images.shape == (12, 24, 32, 3) and scene.format == "llff"
    assert list(scene.splits["test"]) == [0, 8]
    # transforms.json: a normalised frame, equal to the known one up to a similarity
    t = load_scene(out, format="transforms")
    assert t.format == "transforms" and t.images.shape == (12, 48, 64, 3)
    # one rotation q takes every known camera to its normalised pose, and one similarity the
    # centres (float32 poses: tolerances of float32)
    q = t.poses[0, :3, :3].astype(np.float64) @ written.poses[0, :3, :3].T
    qs = np.einsum("nij,nkj->nik", t.poses[:, :3, :3].astype(np.float64), written.poses[:, :3, :3])
    np.testing.assert_allclose(qs, np.broadcast_to(q, qs.shape), atol=1e-5)
    s, rot, shift = umeyama(written.poses[:, :3, 3], t.poses[:, :3, 3].astype(np.float64))
    np.testing.assert_allclose(rot, q, atol=1e-4)
    np.testing.assert_allclose(
        s * written.poses[:, :3, 3] @ rot.T + shift, t.poses[:, :3, 3], atol=1e-5
    )
    assert t.intrinsics[0].focal_x == pytest.approx(k.focal_x)
    assert 0 < t.near < t.far
    np.testing.assert_allclose(
        iio.imread(out / "images" / written.files[3].name), written.stored[3]
    )
    err = capsys.readouterr().err
    assert "writing images" in err and "12 views" in err


@needs_pycolmap
def test_partial_registration_lists_the_left_out_images(rendered, tmp_path, capsys):
    root, written = rendered
    colmap_model(tmp_path / "sparse", written, keep=[0, 2, 3, 5, 7, 9])
    out = tmp_path / "out"
    assert (
        run_cli(root / "images", out, "--colmap-model", tmp_path / "sparse", "--format", "llff")
        == 0
    )
    err = capsys.readouterr().err
    left = [written.files[i].name for i in (1, 4, 6, 8, 10, 11)]
    assert "registered 6 of 12 images; left out: " + ", ".join(left) in err
    assert len(np.load(out / "poses_bounds.npy")) == 6 and not (out / "transforms.json").exists()
    assert sorted(p.name for p in (out / "images").iterdir()) == [
        written.files[i].name for i in (0, 2, 3, 5, 7, 9)
    ]


@needs_pycolmap
def test_too_few_registered_images_fail_cleanly(rendered, tmp_path, capsys):
    root, written = rendered
    colmap_model(tmp_path / "sparse", written, keep=[0, 1])
    out = tmp_path / "out"
    assert run_cli(root / "images", out, "--colmap-model", tmp_path / "sparse") == 2
    assert_failed(capsys, out, "registered 2 of 12 images", "at least 3")


@needs_pycolmap
def test_largest_of_several_models_is_kept():
    from autoint_cli.data.colmap import largest_model

    def model(n):
        rec = pycolmap.Reconstruction()
        cam = pycolmap.Camera(model="PINHOLE", width=8, height=8, params=[8, 8, 4, 4])
        cam.camera_id = 1
        rec.add_camera_with_trivial_rig(cam)
        for i in range(n):
            rec.add_image_with_trivial_frame(
                pycolmap.Image(name=f"{i}.png", camera_id=1, image_id=i + 1),
                pycolmap.Rigid3d(np.eye(4)[:3]),
            )
        return rec

    notes = []
    best = largest_model({0: model(3), 1: model(5), 2: model(4)}, Path("imgs"), notes.append)
    assert best.num_reg_images() == 5
    assert notes == [
        "COLMAP built 3 separate models (5, 4, 3 images); keeping the largest (5 images)"
    ]
    with pytest.raises(UserError, match="registered no images"):
        largest_model({}, Path("imgs"))


def _images(folder: Path, n: int, size=(48, 64)) -> None:
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(n):
        iio.imwrite(folder / f"im{i}.png", rng.integers(0, 255, (*size, 3), dtype=np.uint8))


@needs_pycolmap
def test_bad_inputs_leave_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    _images(tmp_path / "two", 2)
    assert run_cli(tmp_path / "two", out) == 2
    assert_failed(capsys, out, "2 image(s)", "at least 3")

    _images(tmp_path / "mixed", 3)
    iio.imwrite(tmp_path / "mixed" / "im9.png", np.zeros((40, 64, 3), np.uint8))
    assert run_cli(tmp_path / "mixed", out) == 2
    assert_failed(capsys, out, "im9.png", "64x40 differs from 64x48")

    _images(tmp_path / "broken", 3)
    data = (tmp_path / "broken" / "im1.png").read_bytes()
    (tmp_path / "broken" / "im1.png").write_bytes(data[: len(data) // 2])
    assert run_cli(tmp_path / "broken", out) == 2
    assert_failed(capsys, out, "im1.png", "cannot read image")

    (tmp_path / "clip.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + b"junk" * 100)
    assert run_cli(tmp_path / "clip.mp4", out) == 2
    assert_failed(capsys, out, "clip.mp4", "cannot decode video")

    (tmp_path / "notes.txt").write_text("hello")
    assert run_cli(tmp_path / "notes.txt", out) == 2
    assert_failed(capsys, out, "notes.txt", "not a video")

    _images(tmp_path / "ok", 3)
    assert run_cli(tmp_path / "ok", out, "--colmap-model", tmp_path / "nope") == 2
    assert_failed(capsys, out, "COLMAP model folder not found")


@needs_pycolmap
def test_out_must_be_new_or_empty(tmp_path, capsys):
    _images(tmp_path / "ok", 3)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert run_cli(tmp_path / "ok", out) == 2
    assert "folder is not empty" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "mine"


def test_missing_pycolmap_says_how_to_install(tmp_path, monkeypatch, capsys):
    import sys

    _images(tmp_path / "ok", 3)
    monkeypatch.setitem(sys.modules, "pycolmap", None)  # import pycolmap → ImportError
    out = tmp_path / "out"
    assert run_cli(tmp_path / "ok", out) == 2
    assert_failed(capsys, out, 'pip install "autoint[capture]"')


def test_video_frames_evenly_spaced_and_sharpest(tmp_path):
    from autoint_cli.data.capture import sharpness, video_frames

    rng = np.random.default_rng(1)
    frames = rng.integers(0, 255, (30, 48, 64, 3), dtype=np.uint8)
    frames[4] = frames[4] // 8 * 0 + 128  # a flat (maximally "blurry") frame
    iio.imwrite(tmp_path / "v.mp4", frames, plugin="FFMPEG", fps=10)
    files = video_frames(tmp_path / "v.mp4", tmp_path / "f", 5)
    assert [p.name for p in files] == [f"frame_{i:05d}.png" for i in range(5)]
    assert iio.imread(files[0]).shape == (48, 64, 3)
    # window 0 is frames 0-5: its centre (3) by default; never the flat frame 4 when sharpest
    sharp = video_frames(tmp_path / "v.mp4", tmp_path / "s", 5, sharpest=True)
    assert sharpness(iio.imread(sharp[0])) > 10 * sharpness(np.full((48, 64, 3), 128, np.uint8))


# ----------------------------------------------------------------------------- transforms.json


def transforms_scene(root: Path, written, **top) -> dict:
    """A single transforms.json of ``written``'s images (copied in), global intrinsics."""
    (root / "images").mkdir(parents=True)
    frames = []
    for f, pose in zip(written.files, written.poses, strict=True):
        (root / "images" / f.name).write_bytes(f.read_bytes())
        frames.append({"file_path": f"images/{f.stem}", "transform_matrix": pose.tolist()})
    k = written.intrinsics
    js = {"fl_x": k.focal_x, "fl_y": k.focal_y, "cx": k.cx, "cy": k.cy, "w": k.width, "h": k.height}
    js |= {"camera_model": "OPENCV", "k1": 0, "k2": 0, "p1": 0, "p2": 0, "frames": frames} | top
    (root / "transforms.json").write_text(json.dumps(js))
    return js


def test_transforms_json_loads(rendered, tmp_path):
    _, written = rendered
    transforms_scene(tmp_path / "t", written, aabb_scale=4)
    scene = load_scene(tmp_path / "t")
    assert scene.format == "transforms" and scene.images.shape == (12, 48, 64, 3)
    np.testing.assert_allclose(scene.poses, written.poses, atol=1e-6)
    assert (scene.near, scene.far) == (2.0, 6.0) and scene.extra["aabb_scale"] == 4
    assert list(scene.splits["test"]) == [0, 8] and len(scene.splits["train"]) == 10
    half = load_scene(tmp_path / "t", factor=2, near=0.5, far=9.0, holdout_every=4)
    assert half.images.shape == (12, 24, 32, 3) and (half.near, half.far) == (0.5, 9.0)
    assert half.intrinsics[0].focal_x == pytest.approx(written.intrinsics.focal_x / 2)
    assert list(half.splits["test"]) == [0, 4, 8]


def test_transforms_json_per_frame_intrinsics_and_split_lists(rendered, tmp_path):
    _, written = rendered
    js = transforms_scene(tmp_path / "t", written)
    k = written.intrinsics
    for key in ("fl_x", "fl_y", "cx", "cy", "w", "h"):
        del js[key]
    for f in js["frames"]:
        f |= {"camera_angle_x": 2 * math.atan(0.5 * k.width / k.focal_x)}
    js["frames"][1] |= {"fl_x": 80.0, "fl_y": 80.0}
    js |= {"train_filenames": [f"images/{f.stem}" for f in written.files[2:]]}
    js |= {"test_filenames": [f"images/{written.files[0].name}", f"images/{written.files[1].stem}"]}
    (tmp_path / "t" / "transforms.json").write_text(json.dumps(js))
    scene = load_scene(tmp_path / "t")
    assert scene.intrinsics[0].focal_x == pytest.approx(k.focal_x)
    assert scene.intrinsics[1].focal_x == 80.0
    assert list(scene.splits["test"]) == [0, 1] == list(scene.splits["val"])
    assert list(scene.splits["train"]) == list(range(2, 12))


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"k1": 0.05}, ["'k1' is 0.05", "distorted"]),
        ({"camera_model": "OPENCV_FISHEYE"}, ["'camera_model'", "OPENCV_FISHEYE"]),
        ({"fl_x": "500"}, ["'fl_x' must be a number"]),
        ({"frames": []}, ["no 'frames' list"]),
        ({"near": "close"}, ["'near' must be a non-negative number"]),
        ({"frame0": {"transform_matrix": [[1, 0], [0, 1]]}}, ["frame 0", "shape (2, 2)"]),
        ({"frame0": {"file_path": 7}}, ["frame 0 has no 'file_path' string"]),
        ({"frame0": {"file_path": "../outside.png"}}, ["frame 0", "outside the scene folder"]),
        ({"frame0": {"p2": 0.01}}, ["frame 0 'p2' is 0.01"]),
        ({"frame0": None}, ["frame 0 is not a JSON object"]),
    ],
)
def test_bad_transforms_json_is_one_line(rendered, tmp_path, capsys, change, words):
    _, written = rendered
    root = tmp_path / "t"
    js = transforms_scene(root, written)
    if "frame0" in change:
        f = change.pop("frame0")
        js["frames"][0] = None if f is None else js["frames"][0] | f
    js |= change
    (root / "transforms.json").write_text(json.dumps(js))
    (tmp_path / "outside.png").write_bytes(written.files[0].read_bytes())
    assert main(["scene-info", str(root)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"autoint: error: {root}"), err
    for w in words:
        assert w in err[0], err[0]


def test_transforms_json_symlink_out_of_the_folder_is_refused(rendered, tmp_path):
    _, written = rendered
    root = tmp_path / "t"
    transforms_scene(root, written)
    target = root / "images" / f"{written.files[2].name}"
    elsewhere = tmp_path / "elsewhere.png"
    target.rename(elsewhere)
    os.symlink(elsewhere, target)
    with pytest.raises(UserError, match="frame 2 'file_path' resolves outside the folder"):
        load_scene(root)


def test_scene_options_reach_the_loaders(rendered, tmp_path):
    root, _ = rendered
    with pytest.raises(UserError, match="near/far cannot be set with NDC"):
        load_scene(root, factor=1, near=1.0)
    scene = load_scene(root, factor=1, ndc=False, near=0.5, far=7.0, holdout_every=3)
    assert (scene.near, scene.far, scene.ndc) == (0.5, 7.0, False)
    assert list(scene.splits["test"]) == [0, 3, 6, 9]
    assert load_scene(root, factor=1, spherify=True).ndc is False


def test_data_config_fields_are_validated():
    from autoint_cli.config import load_config
    from autoint_cli.training.config import RunConfig

    cfg = load_config(RunConfig, None, ["data.near=0.5", "data.far=3", "data.holdout_every=4"])
    assert (cfg.data.near, cfg.data.far, cfg.data.holdout_every, cfg.data.ndc) == (
        0.5,
        3.0,
        4,
        None,
    )
    for bad, word in [
        (["data.near=3", "data.far=2"], "data.far"),
        (["data.holdout_every=-1"], "data.holdout_every"),
        (["data.ndc=true", "data.spherify=true"], "data.ndc"),
        (["data.near=-1"], "data.near"),
    ]:
        with pytest.raises(UserError, match=word):
            load_config(RunConfig, None, bad)


@needs_pycolmap
def test_sfm_that_registers_nothing_fails_cleanly(tmp_path, capsys):
    """Real COLMAP on unrelated noise images: features, no geometry, no model, and no OUT.
    (A full SfM test on the rendered scene is not here: at test sizes its smooth shading gives
    SIFT too little to register.)"""
    _images(tmp_path / "noise", 4)
    out = tmp_path / "new" / "parents" / "out"  # created for the work, removed with it
    assert run_cli(tmp_path / "noise", out, "--threads", "1") == 2
    err = capsys.readouterr().err
    # the whole schedule, one line per retry saying what changed, and no glog line
    assert (
        "note: retry 1 of 3 (registered 0 of 4): initial-pair triangulation angle 16° → 8°" in err
    )
    assert "note: retry 2 of 3 (registered 0 of 4): initial-pair triangulation angle 8° → 4°" in err
    assert (
        "retry 3 of 3 (registered 0 of 4): SIFT features 8192 → 16384, SIFT peak threshold" in err
    )
    assert "sfm.cc" not in err and "Traceback" not in err
    line = err.strip().splitlines()[-1]
    assert line.startswith("autoint: error: ")
    assert "COLMAP built no model with any of 4 settings: too little overlap" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["noise"]


def test_retry_schedule():
    from autoint_cli.data.sfm import Settings, schedule

    steps = schedule(Settings(), (504, 378))
    assert [s.min_tri_angle for s in steps] == [16, 8, 4, 4]
    assert [s.max_features for s in steps] == [8192, 8192, 8192, 16384]
    assert steps[3].peak_threshold == pytest.approx(0.02 / 3 * 2 / 3)
    assert [s.upsample for s in steps] == [1, 1, 1, 2]
    assert schedule(Settings(), (4032, 3024))[3].upsample == 1  # large photos: not upsampled
    assert [s.min_tri_angle for s in schedule(Settings(min_tri_angle=6), (64, 48))] == [6, 6]
    assert steps[1].changes(steps[0]) == "initial-pair triangulation angle 16° → 8°"


def test_suggested_factor_fits_the_cpu_preset():
    from autoint_cli.data.capture import suggested_factor

    assert suggested_factor(4032, 3024) == 24  # fern's photos: 168×126, the preset's size
    assert suggested_factor(1008, 756) == 6
    assert suggested_factor(496, 368) == 4  # 124×92
    assert suggested_factor(64, 48) == 1  # already small
    assert suggested_factor(168, 126) == 1


@needs_pycolmap
def test_sigterm_stops_cleanly(tmp_path):
    """SIGTERM while COLMAP works (in its child process): exit 143, one line, no C++ stack,
    nothing beside OUT — and the child is gone."""
    import signal
    import subprocess
    import sys
    import time

    _images(tmp_path / "noise", 10, size=(240, 320))
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.Popen(
        [sys.executable, "-m", "autoint_cli", "process-data", "noise", "out", "--threads", "1"],
        cwd=tmp_path,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    lines = []
    for line in proc.stderr:  # plain progress lines: wait until COLMAP's features run
        lines.append(line)
        if line.startswith("features: "):
            break
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    lines += proc.stderr.readlines()
    assert proc.wait(60) == 143, "".join(lines)
    err = "".join(lines)
    assert lines[-1] == "autoint: SIGTERM: process-data stopped; out not written\n", err
    assert "Traceback" not in err and "*** SIGTERM" not in err and "@     0x" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["noise"]
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    assert str(tmp_path) not in ps  # no COLMAP child left working on it


def _uneven(root: Path, written, tmp_path: Path):
    """The rendered views cropped to 62×46 (no multiple of 8) with their COLMAP model."""
    import dataclasses

    (tmp_path / "uneven").mkdir()
    for f in written.files:
        iio.imwrite(tmp_path / "uneven" / f.name, iio.imread(f)[1:47, 1:63])
    k = written.intrinsics
    cropped = dataclasses.replace(k, cx=k.cx - 1, cy=k.cy - 1, width=62, height=46)
    colmap_model(tmp_path / "sparse", dataclasses.replace(written, intrinsics=cropped))
    return tmp_path / "uneven"


@needs_pycolmap
def test_saved_model_reprocesses_to_the_same_scene(rendered, tmp_path, capsys):
    """OUT/colmap/sparse describes the written (cropped) images: process-data on OUT's own
    images and model gives the same images and poses, and writes what it did."""
    root, written = rendered
    images = _uneven(root, written, tmp_path)
    out, again = tmp_path / "out", tmp_path / "again"
    assert run_cli(images, out, "--colmap-model", tmp_path / "sparse") == 0
    first = capsys.readouterr().err
    assert run_cli(out / "images", again, "--colmap-model", out / "colmap" / "sparse") == 0
    second = capsys.readouterr().err
    # the same poses (to a quaternion's round trip through the model files) and intrinsics
    rows, rows2 = np.load(out / "poses_bounds.npy"), np.load(again / "poses_bounds.npy")
    np.testing.assert_allclose(rows2, rows, rtol=0, atol=1e-12)
    ja, jb = (json.loads((d / "transforms.json").read_text()) for d in (out, again))
    assert (
        (ja["cx"], ja["cy"], ja["w"], ja["h"]) == (jb["cx"], jb["cy"], 56, 40) == (28, 20, 56, 40)
    )
    np.testing.assert_allclose(
        [f["transform_matrix"] for f in jb["frames"]],
        [f["transform_matrix"] for f in ja["frames"]],
        atol=1e-12,
    )
    for f in written.files:
        assert (out / "images" / f.name).read_bytes() == (again / "images" / f.name).read_bytes()
        assert iio.imread(out / "images" / f.name).shape == (40, 56, 3)  # 62×46 → 56×40
    assert "56x40" in first and "56x40" in second
    report = json.loads((out / "process_data.json").read_text())
    assert report["crop"] == {"left": 3, "top": 3, "width": 56, "height": 40}
    assert report["registered"] == [f.name for f in written.files] and report["left_out"] == []
    cams = report["cameras"]
    assert cams["structure_from_motion"][0]["params"][2:] == [31.0, 23.0]  # cx, cy of 62×46
    assert cams["written"][0]["params"][2:] == [28.0, 20.0]
    assert cams["written"][0]["width"] == 56 and report["settings"]["downscales"] == []
    assert report["settings"]["structure_from_motion"] is None  # a given model: no SfM run
    # the closing line: a command that trains on a CPU at a factor that divides the images
    assert report["train"] == f"autoint train llff/cpu --data {out} --set data.factor=1"
    assert first.strip().splitlines()[-1].endswith(report["train"])
    assert load_scene(again, factor=8).images.shape == (12, 5, 7, 3)


# ---------------------------------------------------------- transforms.json: alpha, detection


def test_transforms_rgba_alpha_estimates_the_box(written, tmp_path):
    """RGBA views in a transforms.json folder: their alpha reaches ``data.aabb: estimate``."""
    from autoint_cli.config import load_config
    from autoint_cli.training.config import RunConfig
    from autoint_cli.training.run import scene_source

    blender = written["blender"]["train"]
    transforms_scene(tmp_path / "t", blender)
    scene = load_scene(tmp_path / "t", "transforms", keep_alpha=True, background="white")
    alpha = scene.extra["alpha"]
    assert alpha.shape == (len(blender.files), 32, 32)
    np.testing.assert_allclose(alpha, blender.alpha, atol=1 / 255)
    assert 0.05 < alpha.mean() < 0.95  # a real mask, not ones
    cfg = load_config(RunConfig, None, [f"data.path={tmp_path / 't'}", "data.aabb=estimate"])
    source = scene_source(cfg, training=False)
    box = np.asarray(source.box)
    assert box.shape == (2, 3) and (box[0] < box[1]).all()


def test_transforms_folder_format_hints(rendered, tmp_path, capsys):
    _, written = rendered
    transforms_scene(tmp_path / "t", written)
    assert main(["scene-info", str(tmp_path / "t"), "--format", "transforms"]) == 0
    assert "(transforms)" in capsys.readouterr().out
    assert main(["scene-info", str(tmp_path / "t"), "--format", "blender"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "transforms_train.json: split file not found" in err[0], err
    assert "set data.format=transforms" in err[0]


def test_a_factor_that_does_not_divide_names_those_that_do():
    from autoint_cli.data.images import check_factor

    with pytest.raises(UserError) as e:
        check_factor(Path("a.png"), (368, 496), 24)  # what process-data wrote, llff/cpu's 24
    assert str(e.value) == (
        "a.png: downscale factor 24 does not divide the image size 496x368 (W x H); factors "
        "that do: 2, 4, 8, 16 (data.factor)"
    )
    with pytest.raises(UserError, match="only 1 does"):
        check_factor(Path("a.png"), (47, 61), 2)
