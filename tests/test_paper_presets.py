"""Every paper preset resolves to the published settings: AutoInt's (the paper and its official
configs) for `model: autoint` and NeRF's (Mildenhall et al., the official configs) for
`model: nerf`, on both datasets, including the per-scene names that `autoint reproduce` uses."""

from __future__ import annotations

from operator import attrgetter

import pytest

from autoint_cli.config import load_config
from autoint_cli.presets import resolve_config
from autoint_cli.training.config import RunConfig

BLENDER = ("blender/paper", "blender/lego")
LLFF = ("llff/paper", "llff/fern")
# AutoInt: 10 Linear layers of width 256 with Swish, N = 32 sections of 4 samples, the
# sampling network, Adam at 5e-4; 4096 rays per step on Blender (4 views × 1024), 1024 on LLFF.
AUTOINT = {"width": 256, "layers": 10, "activation": "swish", "n_sections": 32,
           "samples_per_section": 4, "sampler.kind": "paper"}  # fmt: skip
# NeRF: 8 × 256 ReLU trunk with the input joining after layer 4 (skips=[4]), L = 10 / 4
# encoding bands, 64 coarse + 128 fine samples; raw σ noise 1.0 on LLFF, none on Blender.
NERF = {"width": 256, "layers": 8, "skip": 4, "position_bands": 10, "direction_bands": 4,
        "samples": 64, "sampler.kind": "coarse-fine", "sampler.fine": 128}  # fmt: skip


def resolved(preset: str, *overrides: str) -> RunConfig:
    return load_config(RunConfig, resolve_config(preset), list(overrides))


@pytest.mark.parametrize("preset", BLENDER + LLFF)
def test_autoint_paper_settings(preset):
    cfg = resolved(preset)
    assert {k: attrgetter(k)(cfg.field) for k in AUTOINT} == AUTOINT
    assert cfg.train.lr == 5e-4
    assert cfg.train.rays_per_step == (4096 if preset in BLENDER else 1024)


@pytest.mark.parametrize("preset", BLENDER + LLFF)
def test_nerf_paper_settings(preset):
    cfg = resolved(preset, "model=nerf")
    assert {k: attrgetter(k)(cfg.nerf) for k in NERF} == NERF
    assert cfg.nerf.raw_noise_std == (0.0 if preset in BLENDER else 1.0)
    assert cfg.train.lr == 5e-4


@pytest.mark.parametrize("preset", BLENDER + LLFF)
def test_data_conventions(preset):
    data = resolved(preset).data
    if preset in BLENDER:  # full 800², composited on white
        assert (data.format, data.factor, data.background) == ("blender", 1, "white")
    else:  # 504×378 (1/8), forward-facing in NDC
        assert (data.format, data.factor, data.spherify) == ("llff", 8, None)
        assert data.ndc in (None, True)
