"""Shared fixtures: small built-in scenes written once per session, so no test needs a
downloaded dataset."""

from __future__ import annotations

import os
import shutil

import pytest
import torch

from autoint_cli.data import builtin

# One intra-op thread: the suite's tensors are small, and on a shared 2-core machine OpenMP
# spin-waiting with 2 threads makes small ops tens of times slower.
torch.set_num_threads(1)
os.environ.setdefault("OMP_NUM_THREADS", "1")
# The suite's scenes live in temporary folders: caching their decoded images would only fill
# the user's cache (tests/test_scene_cache.py turns it on in a private folder).
os.environ["AUTOINT_SCENE_CACHE"] = "0"

SIZE = 32  # LLFF: 32 × 24


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


@pytest.fixture(scope="session")
def written(tmp_path_factory):
    """The built-in scene in all three formats at 32 px, with what each writer stored."""
    root = tmp_path_factory.mktemp("builtin")
    return {
        "root": root,
        "blender": builtin.write_blender(
            root / "blender", SIZE, views=6, test_views=2, seed=1, n_samples=96
        ),
        "llff": builtin.write_llff(
            root / "llff", SIZE, views=10, seed=2, factors=(2,), n_samples=96
        ),
        "deepvoxels": builtin.write_deepvoxels(
            root / "deepvoxels", SIZE, views=6, seed=3, n_samples=96
        ),
    }


@pytest.fixture
def scene_copy(written, tmp_path):
    """``scene_copy(fmt)`` → a private copy of the built-in scene folder, safe to break."""

    def copy(fmt: str):
        dst = tmp_path / fmt
        shutil.copytree(written["root"] / fmt, dst)
        return dst

    return copy
