"""CPU results are bit-identical to the recorded reference: the device-resident generators,
the on-device loss sums (one host sync per step) and the batcher move changed no CPU number.

The hashes are sha256 (first 16 hex digits) of the model weights after 4 training steps with
fixed seeds, recorded with the CPU build of torch 2.13.0, once per CPU kernel set (AVX512 and
AVX2 kernels round differently). NeRF's numbers changed by design with the faithful-NeRF change
(last δ = 1e10, NeRF's skip layout, world view directions), and all of them when each chunk's
jitter got its own stream keyed by (seed, step, first ray) for data-parallel training
(`distributed.piece_seed`). Another torch version or CPU kernel set may legitimately
change them: re-record then, from a commit known to be right.
"""

from __future__ import annotations

import hashlib

import pytest
import torch

from autoint_cli.config import load_config
from autoint_cli.training.config import RunConfig
from autoint_cli.training.run import scene_source
from autoint_cli.training.trainer import Trainer

TINY = [
    "field.n_sections=4", "field.samples_per_section=2", "field.width=16", "field.layers=3",
    "field.position_bands=3", "field.orientation_bands=1", "field.sampler.width=16",
    "field.sampler.layers=2", "train.rays_per_step=64", "train.chunk=32", "train.lr=5e-3",
    "train.val_every=0", "render.chunk=512", "nerf.width=16", "nerf.layers=3",
    "nerf.samples=8", "nerf.sampler.fine=8", "nerf.position_bands=3",
    "nerf.direction_bands=1", "nerf.skip=0", "train.steps=4",
]  # fmt: skip
BOX = "data.aabb=[[-1,-1,-1],[1,1,1]]"
# name: (scene, overrides, {CPU kernel set: (weights hash, last loss)}). The kernel set is
# torch's dispatch level (`torch.backends.cpu.get_cpu_capability()`): AVX512 and AVX2 kernels
# round differently, so each has its own record (AVX2 recorded on main at 66af7ee).
CASES = {
    "autoint": ("blender", [], {
        "AVX512": ("47653b769e318ed0", 0.05332620069384575),
        "AVX2": ("e9922609d2bd2ab9", 0.0533261988312006),
    }),
    "autoint_aabb": ("blender", [BOX], {
        "AVX512": ("ca5b11c39544d1e7", 0.04776356369256973),
        "AVX2": ("a6c3bba014ae3c6c", 0.04776356369256973),
    }),
    "nerf_aabb": ("blender", ["model=nerf", BOX], {
        "AVX512": ("6261de41beb2debd", 0.21265383064746857),
        "AVX2": ("72ef62a816e94494", 0.21265383064746857),
    }),
    "nerf_llff": ("llff", ["model=nerf", "data.factor=2"], {
        "AVX512": ("af1b9be3ab867009", 0.2546497881412506),
        "AVX2": ("aaded1172e1ddd68", 0.2546497881412506),
    }),
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(CASES))
def test_training_steps_match_the_recorded_cpu_reference(written, tmp_path, name):
    scene, extra, records = CASES[name]
    kernels = torch.backends.cpu.get_cpu_capability()
    if kernels not in records:
        pytest.skip(f"no reference recorded for {kernels} CPU kernels (only {', '.join(records)})")
    digest, loss = records[kernels]
    cfg = load_config(RunConfig, None, [*TINY, f"data.path={written['root'] / scene}", *extra])
    trainer = Trainer(cfg, tmp_path, scene_source(cfg), torch.device("cpu"))
    logs = [trainer.train_step() for _ in range(4)]
    h = hashlib.sha256()
    for _, v in sorted(trainer.model.state_dict().items()):
        h.update(v.detach().contiguous().numpy().tobytes())
    assert (h.hexdigest()[:16], logs[-1].loss) == (digest, loss)
