"""LLFF loader: poses_bounds.npy semantics against hand computations, and the built-in scene."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autoint_cli.data import load_scene
from autoint_cli.errors import UserError
from autoint_cli.fileio import write_png


def rot_y(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def write_hand_scene(root, t, bds, R, hwf=(24, 32, 40.0), images=(("images", 24, 32),)):
    """poses_bounds.npy written by hand: columns [down, right, back] = [−up, right, back]."""
    rows = []
    for ti, b in zip(t, bds, strict=True):
        m = np.stack([-R[:, 1], R[:, 0], R[:, 2], ti, hwf], 1)  # 3×5
        rows.append(np.concatenate([m.ravel(), b]))
    root.mkdir(parents=True, exist_ok=True)
    np.save(root / "poses_bounds.npy", np.array(rows))
    rng = np.random.default_rng(0)
    for folder, h, w in images:
        for i in range(len(t)):
            write_png(root / folder / f"IMG_{i:04d}.png", rng.random((h, w, 3)))
    return root


T = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 4.0, 1.0], [1.0, 1.0, -1.0]])
BDS = np.array([[4.0, 40.0], [5.0, 50.0], [2.0, 30.0], [3.0, 20.0]])


def test_pose_semantics_by_hand(tmp_path):
    R = rot_y(10.0)
    root = write_hand_scene(tmp_path / "s", T, BDS, R)
    scene = load_scene(root, factor=2, ndc=False)
    # bd_factor: sc = 1 / (min bound · 0.75) = 1 / 1.5
    sc = 1 / (2.0 * 0.75)
    np.testing.assert_allclose(scene.bounds, BDS * sc, rtol=1e-6)
    assert scene.bounds.min() == pytest.approx(1 / 0.75)
    # shared rotation R: the average pose is [R | sc·mean(t)], so recentred poses have rotation
    # I and centre Rᵀ·sc·(t − mean t)
    for i in range(4):
        np.testing.assert_allclose(scene.poses[i, :3, :3], np.eye(3), atol=1e-6)
        np.testing.assert_allclose(
            scene.poses[i, :3, 3], R.T @ (sc * (T[i] - T.mean(0))), atol=1e-6
        )
    np.testing.assert_allclose(scene.poses[:, 3], [[0, 0, 0, 1]] * 4)
    # factor 2 from images/ (24×32): 12×16, focal 40 / 2, principal point at the centre
    assert scene.images.shape == (4, 12, 16, 3)
    k = scene.intrinsics[0]
    assert (k.focal_x, k.focal_y, k.cx, k.cy, k.height, k.width) == (20.0, 20.0, 8.0, 6.0, 12, 16)
    # non-NDC near/far: NeRF's 0.9 · min and max of the rescaled bounds
    assert scene.near == pytest.approx(0.9 / 0.75) and scene.far == pytest.approx(50 * sc)
    assert not scene.ndc


def test_axis_change_without_recentering(tmp_path):
    R = rot_y(30.0) @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])  # arbitrary rotation
    root = write_hand_scene(tmp_path / "s", T, BDS, R)
    scene = load_scene(root, factor=1, recenter=False, bd_factor=None)
    for i in range(4):
        np.testing.assert_allclose(scene.poses[i, :3, :3], R, atol=1e-6)
        np.testing.assert_allclose(scene.poses[i, :3, 3], T[i], atol=1e-6)
    np.testing.assert_allclose(scene.bounds, BDS)


def test_images_factor_folder_is_preferred(tmp_path):
    root = write_hand_scene(
        tmp_path / "s", T, BDS, np.eye(3), images=(("images", 24, 32), ("images_2", 12, 16))
    )
    for i in range(4):  # distinguishable content: images_2 is constant 0.5
        write_png(root / "images_2" / f"IMG_{i:04d}.png", np.full((12, 16, 3), 128 / 255))
    np.testing.assert_allclose(load_scene(root, factor=2).images, 128 / 255, atol=1e-7)
    assert load_scene(root, factor=4).images.shape == (4, 6, 8, 3)  # resized from images/
    (root / "images").rename(root / "full")  # no images/: factor 4 = images_2 ÷ 2
    np.testing.assert_allclose(load_scene(root, factor=4).images, 128 / 255, atol=1e-7)
    assert load_scene(root, factor=4).intrinsics[0].focal_x == pytest.approx(
        load_scene(root, factor=2).intrinsics[0].focal_x / 2
    )


def test_splits_ndc_and_spiral(tmp_path):
    n = 17
    t = np.stack([np.linspace(-1, 1, n), np.sin(np.arange(n)), np.zeros(n)], 1)
    bds = np.stack([np.full(n, 3.0), np.full(n, 30.0)], 1)
    root = write_hand_scene(tmp_path / "s", t, bds, rot_y(5.0), images=(("images_8", 3, 4),))
    scene = load_scene(root)  # LLFF default factor 8, from images_8/
    assert scene.splits["test"].tolist() == [0, 8, 16] == scene.splits["val"].tolist()
    assert scene.splits["train"].tolist() == [i for i in range(n) if i % 8]
    assert scene.ndc and (scene.near, scene.far) == (0.0, 1.0) and scene.ndc_near == 1.0
    assert scene.intrinsics[0].focal_x == pytest.approx(40.0 / 8)
    sp = scene.render_poses
    assert sp.shape == (120, 4, 4) and np.isfinite(sp).all()
    rot = sp[:, :3, :3]
    np.testing.assert_allclose(
        rot @ rot.transpose(0, 2, 1), np.eye(3)[None].repeat(120, 0), atol=1e-5
    )
    # the spiral looks forward (back axis ≈ +z after recentering) around the mean camera
    assert (sp[:, 2, 2] > 0.9).all()
    assert np.abs(sp[:, :3, 3].mean(0)).max() < 0.5


def test_spherify_is_finite_and_unit_radius(tmp_path):
    n = 12
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    t = np.stack([3 * np.cos(ang), 3 * np.sin(ang), np.full(n, 1.0)], 1)
    rows_r = []
    for p in t:  # cameras around a ring looking at the origin
        back = p / np.linalg.norm(p)
        right = np.cross([0, 0, 1.0], back)
        right /= np.linalg.norm(right)
        rows_r.append(np.stack([right, np.cross(back, right), back], 1))
    root = tmp_path / "s"
    write_hand_scene(root, t, np.tile([1.0, 6.0], (n, 1)), np.eye(3), images=(("images", 6, 8),))
    arr = np.load(root / "poses_bounds.npy")
    for i, R in enumerate(rows_r):
        m = arr[i, :15].reshape(3, 5)
        m[:, :3] = np.stack([-R[:, 1], R[:, 0], R[:, 2]], 1)
        arr[i, :15] = m.ravel()
    np.save(root / "poses_bounds.npy", arr)
    scene = load_scene(root, factor=1, spherify=True)
    assert not scene.ndc and scene.render_poses.shape == (120, 4, 4)
    r = np.linalg.norm(scene.poses[:, :3, 3], axis=-1)
    assert np.sqrt(np.mean(r**2)) == pytest.approx(1.0, rel=1e-5)


def test_builtin_round_trip(written):
    w = written["llff"]
    root = written["root"] / "llff"
    raw = load_scene(root, factor=1, recenter=False, bd_factor=None)
    assert raw.images.shape == (10, 24, 32, 3) and raw.background == "white"
    np.testing.assert_allclose(raw.images, w.stored / 255.0, atol=1e-7)
    assert np.abs(raw.images - w.rgb).max() <= 0.5 / 255 + 1e-6
    np.testing.assert_allclose(raw.poses, w.poses, atol=1e-5)
    assert raw.intrinsics[0].focal_x == pytest.approx(w.intrinsics.focal_x)
    # images_2 (written) vs factor 4 (resized from images/ on load): both box means
    full = raw.images
    small2 = load_scene(root, factor=2).images
    small4 = load_scene(root, factor=4).images
    np.testing.assert_allclose(
        small2, full.reshape(10, 12, 2, 16, 2, 3).mean((2, 4)), atol=0.6 / 255
    )
    np.testing.assert_allclose(small4, full.reshape(10, 6, 4, 8, 4, 3).mean((2, 4)), atol=1e-6)
    # the bounding box follows the rescaling and recentring into the loaded frame
    scene = load_scene(root, factor=2)
    m = scene.extra["world_from_file"]
    corners = np.array([[-1.3, -1.3, -1.3, 1], [1.3, 1.3, 1.3, 1]]) @ m.T
    assert np.all(scene.bounding_box[0] <= corners[:, :3].min(0) + 1e-5)
    with pytest.raises(UserError, match="does not divide"):
        load_scene(root, factor=5)
