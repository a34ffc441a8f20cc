"""The decoded-scene cache: hits, misses after a source file changes, corrupt entries, opt-out."""

from __future__ import annotations

import os

import numpy as np
import pytest

from autoint_cli.data import builtin
from autoint_cli.data import images as imgs
from autoint_cli.data.blender import load_blender


@pytest.fixture()
def scene(tmp_path, monkeypatch):
    """A 16-px Blender scene and a private, enabled cache; counts image decodes."""
    builtin.write_blender(tmp_path / "scene", 16, views=3, test_views=1, seed=4, n_samples=32)
    monkeypatch.setenv("AUTOINT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("AUTOINT_SCENE_CACHE", "1")
    decodes = []
    real = imgs.read_image
    monkeypatch.setattr(imgs, "read_image", lambda p: decodes.append(p) or real(p))
    return tmp_path / "scene", tmp_path / "cache" / "scenes", decodes


def entries(folder):
    return sorted(folder.glob("*.npz")) if folder.exists() else []


def test_second_load_is_a_hit_with_identical_arrays(scene):
    root, cache, decodes = scene
    first = load_blender(root, factor=2, keep_alpha=True)
    n = len(decodes)
    assert n == 5 and len(entries(cache)) == 1
    second = load_blender(root, factor=2, keep_alpha=True)
    assert len(decodes) == n  # nothing decoded
    np.testing.assert_array_equal(first.images, second.images)
    np.testing.assert_array_equal(first.extra["alpha"], second.extra["alpha"])
    assert first.images.shape == (5, 8, 8, 3)
    # another factor, background or array set is another entry
    load_blender(root, factor=1)
    load_blender(root, factor=2, background="black")
    load_blender(root, factor=2)
    assert len(entries(cache)) == 4


def test_touching_a_file_misses(scene):
    root, cache, decodes = scene
    load_blender(root, factor=2)
    png = next((root / "train").glob("*.png"))
    st = png.stat()
    os.utime(png, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    n = len(decodes)
    load_blender(root, factor=2)
    assert len(decodes) == n + 5 and len(entries(cache)) == 2


def test_corrupt_entry_is_ignored_and_rebuilt(scene):
    root, cache, decodes = scene
    ref = load_blender(root, factor=2).images
    (entry,) = entries(cache)
    entry.write_bytes(entry.read_bytes()[:100])  # truncated
    n = len(decodes)
    again = load_blender(root, factor=2).images
    assert len(decodes) == n + 5
    np.testing.assert_array_equal(ref, again)
    with np.load(entry, allow_pickle=False) as z:  # rewritten whole
        np.testing.assert_array_equal(z["images"], ref)
    assert not list(cache.glob("*.tmp"))


def test_opt_out_writes_nothing(scene, monkeypatch):
    root, cache, decodes = scene
    monkeypatch.setenv("AUTOINT_SCENE_CACHE", "0")
    load_blender(root, factor=2)
    load_blender(root, factor=2)
    assert len(decodes) == 10 and entries(cache) == []
