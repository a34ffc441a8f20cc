"""Blender (NeRF-synthetic) loader, on the built-in scene written in that format."""

from __future__ import annotations

import json
import math

import numpy as np

from autoint_cli.data import load_scene
from autoint_cli.data.procedural import CAMERA_ANGLE_X


def box_mean(img, f):
    n, h, w, c = img.shape
    return img.reshape(n, h // f, f, w // f, f, c).mean((2, 4))


def stored_white(written):
    """What the loader must produce: the stored 8-bit straight RGBA composited on white."""
    rgba = np.concatenate([written[s].stored for s in ("train", "val", "test")]) / 255.0
    return rgba[..., :3] * rgba[..., 3:] + (1 - rgba[..., 3:])


def test_round_trip_images_poses_intrinsics(written):
    w = written["blender"]
    scene = load_scene(written["root"] / "blender")
    assert scene.format == "blender" and scene.images.dtype == np.float32
    assert scene.images.shape == (10, 32, 32, 3)
    assert {k: v.tolist() for k, v in scene.splits.items()} == {
        "train": [0, 1, 2, 3, 4, 5],
        "val": [6, 7],
        "test": [8, 9],
    }
    np.testing.assert_allclose(scene.images, stored_white(w), atol=1e-6)
    rendered = np.concatenate([w[s].rgb for s in ("train", "val", "test")])
    assert np.abs(scene.images - rendered).max() < 2.5 / 255  # 8-bit rgb and alpha
    poses = np.concatenate([w[s].poses for s in ("train", "val", "test")])
    np.testing.assert_allclose(scene.poses, poses, atol=1e-6)
    f = 0.5 * 32 / math.tan(0.5 * CAMERA_ANGLE_X)
    k = scene.intrinsics[0]
    assert (k.focal_x, k.focal_y, k.cx, k.cy, k.height, k.width) == (f, f, 16.0, 16.0, 32, 32)
    assert (scene.near, scene.far) == (2.0, 6.0)
    assert scene.render_poses.shape == (40, 4, 4)
    np.testing.assert_allclose(
        np.linalg.norm(scene.render_poses[:, :3, 3], axis=-1), 4.0, rtol=1e-5
    )
    np.testing.assert_allclose(scene.bounding_box, [[-1.3] * 3, [1.3] * 3])


def test_factor_is_area_downscale_after_compositing(written):
    full = load_scene(written["root"] / "blender")
    half = load_scene(written["root"] / "blender", factor=2)
    assert half.images.shape == (10, 16, 16, 3)
    np.testing.assert_allclose(half.images, box_mean(full.images, 2), atol=1e-6)
    assert half.intrinsics[0].focal_x == full.intrinsics[0].focal_x / 2
    assert (half.intrinsics[0].cx, half.intrinsics[0].height) == (8.0, 16)


def test_backgrounds_black_and_none(written):
    rgba = np.concatenate([written["blender"][s].stored for s in ("train", "val", "test")]) / 255
    black = load_scene(written["root"] / "blender", background="black")
    np.testing.assert_allclose(black.images, rgba[..., :3] * rgba[..., 3:], atol=1e-6)
    none = load_scene(written["root"] / "blender", background="none")
    assert none.images.shape[-1] == 4 and none.background == "none"
    np.testing.assert_allclose(none.images, rgba, atol=1e-6)
    # RGBA downscale averages premultiplied colour: compositing afterwards = downscaled white
    small = load_scene(written["root"] / "blender", background="none", factor=2).images
    white = load_scene(written["root"] / "blender", factor=2).images
    comp = small[..., :3] * small[..., 3:] + (1 - small[..., 3:])
    np.testing.assert_allclose(comp, white, atol=1e-5)


def test_eval_subset_and_split_choice(written):
    scene = load_scene(written["root"] / "blender", eval_every=2, splits=("train", "test"))
    assert scene.splits["train"].size == 6 and scene.splits["test"].tolist() == [6]
    np.testing.assert_allclose(scene.poses[6], written["blender"]["test"].poses[0], atol=1e-6)


def test_per_frame_intrinsics_override_camera_angle(scene_copy):
    root = scene_copy("blender")
    for split in ("train", "val", "test"):
        js = root / f"transforms_{split}.json"
        meta = json.loads(js.read_text())
        del meta["camera_angle_x"]
        meta["w"], meta["h"] = 64, 64  # intrinsics given for 64², images are 32²: halved
        for fr in meta["frames"]:
            fr.update(fl_x=100.0, fl_y=90.0, cx=30.0, cy=34.0)
        js.write_text(json.dumps(meta))
    k = load_scene(root).intrinsics[3]
    assert (k.focal_x, k.focal_y, k.cx, k.cy) == (50.0, 45.0, 15.0, 17.0)
