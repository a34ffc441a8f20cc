"""DeepVoxels loader, on the built-in scene written in that format."""

from __future__ import annotations

import shutil

import numpy as np

from autoint_cli.data import load_scene


def test_round_trip_and_opencv_flip(written):
    w = written["deepvoxels"]
    scene = load_scene(written["root"] / "deepvoxels")
    assert scene.format == "deepvoxels" and scene.images.shape == (6, 32, 32, 3)
    np.testing.assert_allclose(scene.images, w.stored / 255.0, atol=1e-6)
    np.testing.assert_allclose(scene.poses, w.poses, atol=1e-6)
    # the file holds OpenCV axes: its camera y and z columns are the negated OpenGL ones
    raw = np.loadtxt(w.files[0].parent.parent / "pose" / "000000.txt").reshape(4, 4)
    np.testing.assert_allclose(raw[:3, 1:3], -w.poses[0][:3, 1:3], atol=1e-12)
    # NeRF's near/far: mean camera distance (4) ∓ 1
    np.testing.assert_allclose((scene.near, scene.far), (3.0, 5.0), rtol=1e-6)
    k = scene.intrinsics[0]
    np.testing.assert_allclose((k.focal_x, k.cx, k.cy), (w.intrinsics.focal_x, 16, 16))


def test_seeded_split(written):
    a = load_scene(written["root"] / "deepvoxels", seed=0).splits
    b = load_scene(written["root"] / "deepvoxels", seed=0).splits
    c = [load_scene(written["root"] / "deepvoxels", seed=s).splits["train"] for s in (1, 2, 3)]
    assert a["train"].tolist() == b["train"].tolist()
    assert any(x.tolist() != a["train"].tolist() for x in c)
    assert len(a["train"]) == 3 and sorted(a["train"].tolist() + a["val"].tolist()) == list(
        range(6)
    )
    assert a["test"].tolist() == a["val"].tolist()


def test_intrinsics_rescaled_to_image_size(scene_copy):
    root = scene_copy("deepvoxels")
    lines = (root / "intrinsics.txt").read_text().splitlines()
    f = float(lines[0].split()[0])
    lines[0] = f"{2 * f} 32 32 0."
    lines[4] = "64 64"  # the file describes 64² images; the stored ones are 32²
    (root / "intrinsics.txt").write_text("\n".join(lines) + "\n")
    k = load_scene(root, factor=2).intrinsics[0]
    np.testing.assert_allclose((k.focal_x, k.cx, k.cy, k.height), (f / 2, 8, 8, 16))


def test_release_layout_with_split_folders(written, tmp_path):
    src = written["root"] / "deepvoxels"
    for split in ("train", "validation", "test"):
        shutil.copytree(src, tmp_path / split / "cube")
    scene = load_scene(tmp_path, format="deepvoxels", scene="cube")
    assert [v.tolist() for v in scene.splits.values()] == [
        list(range(6)),
        list(range(6, 12)),
        list(range(12, 18)),
    ]
