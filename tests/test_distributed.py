"""Data-parallel training and rendering under torch.distributed (gloo, 2 CPU processes).

Two processes with global batch B must compute what one process computes with batch B from
the same rays (`distributed.batch_pieces`: the same pieces, each with its own jitter stream,
several per rank, their gradients summed in global piece order: bit-identical parameters),
a 2-process `autoint train` stopped by SIGTERMs to all its processes (as SLURM sends them) must
resume to the result of an uninterrupted run, and a 2-process render must give the images of a
1-process render.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from autoint_cli import distributed
from autoint_cli.config import load_config
from autoint_cli.errors import UserError
from autoint_cli.evaluation.views import RenderRequest, render_split
from autoint_cli.training.checkpoint import latest_checkpoint
from autoint_cli.training.config import RunConfig
from autoint_cli.training.logs import read_log
from autoint_cli.training.run import scene_source
from autoint_cli.training.trainer import Trainer, build_model

CPU = torch.device("cpu")
TINY = [
    "data.path=builtin", "data.builtin_size=10", "data.builtin_views=4", "data.val_views=3",
    "field.n_sections=4", "field.samples_per_section=2", "field.width=16", "field.layers=3",
    "field.position_bands=3", "field.orientation_bands=0", "field.sampler.width=16",
    "field.sampler.layers=2", "nerf.width=16", "nerf.layers=3", "nerf.samples=6",
    "nerf.sampler.fine=6", "nerf.position_bands=3", "nerf.direction_bands=1", "nerf.skip=0",
    "nerf.raw_noise_std=1.0", "train.rays_per_step=128", "train.chunk=32", "train.lr=3e-3",
    "train.threads=1", "train.log_every=1", "render.chunk=4096", "device=cpu",
]  # fmt: skip
STEPS = {"autoint": 3, "nerf": 3, "grid": 3}
# "grid": AutoInt with the grid sampler: each rank's pieces feed the grid; the ranks' updates
# are maximised over the ranks, so the grid too must equal one process's
GRID = [
    "model=autoint",
    "field.sampler.kind=grid",
    "field.sampler.resolution=6",
    "field.sampler.warmup=1",
]
# 128 rays in pieces of 32: each of 2 ranks renders 2 pieces, so the step gradient is a sum of
# 4 pieces that 1 and 2 processes must add in the same order (`distributed.PieceSum`) to agree
# bit for bit; DDP's per-rank sums differed by ~3e-7 here.
TOL = 0.0


def tiny(model: str, *extra: str) -> RunConfig:
    which = GRID if model == "grid" else [f"model={model}"]
    return load_config(
        RunConfig, None, [*TINY, *which, f"train.steps={STEPS[model]}",
                          "train.val_every=2", "train.ckpt_every=100", *extra]
    )  # fmt: skip


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def max_diff(a: dict, b: dict) -> float:
    assert a.keys() == b.keys()
    return max(float((a[k].float() - b[k].float()).abs().max()) for k in a)


def validation(record: dict) -> torch.Tensor:
    """A validation record as a tensor [PSNR, views] (saved without pickled objects)."""
    return torch.tensor([record["val_psnr"], record["val_views"]], dtype=torch.float64)


def fit_each_model(root: Path, tag: str) -> tuple[dict, dict]:
    """`Trainer.fit` of every model in ``root/<model>-<tag>``: ({model: state, model-val:
    validation}, {model: trainer})."""
    found, trainers = {}, {}
    for model in STEPS:
        cfg = tiny(model)
        trainer = Trainer(cfg, root / f"{model}-{tag}", scene_source(cfg), CPU)
        trainer.fit()
        found[model] = trainer.model.state_dict()
        found[f"{model}-val"] = validation(trainer.history[-1])
        trainers[model] = trainer
    return found, trainers


def _worker(rank: int, world: int, port: int, root: Path) -> None:
    """One rank: train both models with `Trainer.fit`, then render the test split with the
    one-process AutoInt weights; rank 0 saves what it got for the test to compare."""
    torch.set_num_threads(1)
    dist.init_process_group(
        "gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world
    )
    try:
        found, _ = fit_each_model(root, "ddp")
        cfg = tiny("autoint")
        model_ = build_model(cfg)
        model_.load_state_dict(torch.load(root / "autoint-ref.pt", weights_only=True))
        res = render_split(
            model_.eval(),
            scene_source(cfg),
            RenderRequest.for_run(cfg, "test"),
            root / "render-ddp",
            CPU,
        )
        found["views"] = torch.tensor(res.views)
        found["rgb"] = torch.from_numpy(np.stack(res.rgb))
        torch.save(found, root / f"rank{rank}.pt")
    finally:
        dist.destroy_process_group()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One process (in the test) and two spawned processes trained from the same config."""
    root = tmp_path_factory.mktemp("ddp")
    ref, trainers = fit_each_model(root, "ref")
    autoint = trainers["autoint"]
    torch.save(autoint.model.state_dict(), root / "autoint-ref.pt")
    cfg = tiny("autoint")
    res = render_split(
        autoint.model.eval(),
        scene_source(cfg),
        RenderRequest.for_run(cfg, "test"),
        root / "render-1",
        CPU,
    )
    ref["rgb"] = torch.from_numpy(np.stack(res.rgb))
    ref["views"] = torch.tensor(res.views)
    mp.spawn(_worker, args=(2, free_port(), root), nprocs=2, join=True)
    got = torch.load(root / "rank0.pt", weights_only=True)
    got["rank1"] = torch.load(root / "rank1.pt", weights_only=True)["views"]
    return root, ref, got


@pytest.mark.parametrize("model", sorted(STEPS))
def test_two_processes_train_the_parameters_of_one(runs, model):
    _, ref, got = runs
    diff = max_diff(ref[model], got[model])
    print(f"{model}: max |Δparam| 1 vs 2 processes = {diff:.3g}")
    assert diff <= TOL
    # validation views are split over the ranks (2 + 1) and reduced: the one-process record
    (psnr, views), (ref_psnr, ref_views) = got[f"{model}-val"], ref[f"{model}-val"]
    assert views == ref_views == 3
    assert psnr == pytest.approx(float(ref_psnr), abs=1e-4)


def test_two_process_render_gathers_the_images_of_one(runs):
    root, ref, got = runs
    assert got["views"].tolist() == ref["views"].tolist() == [0, 1, 2, 3, 4]
    assert got["rank1"].tolist() == [3, 4]  # rank 1 rendered its share only
    assert torch.equal(got["rgb"], ref["rgb"])
    # each rank wrote its own images; rank 0 the stats of all views
    pngs = sorted(p.name for p in (root / "render-ddp").glob("rgb_*.png"))
    assert pngs == [f"rgb_{i:03d}.png" for i in range(5)]
    stats = json.loads((root / "render-ddp" / "stats.json").read_text())
    assert (stats["views"], len(stats["ms_per_frame"])) == (5, 5)


def test_ranks_draw_disjoint_pieces_covering_the_batch():
    assert [distributed.share_range(10, r, 3) for r in range(3)] == [(0, 4), (4, 7), (7, 10)]
    pieces = [distributed.batch_pieces(100, 32, r, 2) for r in range(2)]
    assert pieces == [[(0, 32), (32, 50)], [(50, 82), (82, 100)]]
    # the same pieces as one process whenever each share is a multiple of the chunk
    assert sum((distributed.batch_pieces(128, 32, r, 2) for r in range(2)), []) == (
        distributed.batch_pieces(128, 32, 0, 1)
    )
    assert distributed.piece_seed(0, 5, 0) != distributed.piece_seed(0, 5, 32)
    assert distributed.piece_seed(0, 5, 0) != distributed.piece_seed(0, 6, 0)
    assert distributed.piece_seed(0, 5, 0) == distributed.piece_seed(0, 5, 0) < 2**63
    with pytest.raises(UserError, match="rays_per_step 1: must be ≥ the number of processes"):
        distributed.batch_pieces(1, 32, 0, 2)


def _checkpoint_step(folder: Path) -> int:
    path = latest_checkpoint(folder)
    return 0 if path is None else torch.load(path, weights_only=True)["step"]


def _children(pid: int) -> list[int]:
    """The pids whose parent is ``pid`` (Linux /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError):
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) == pid:
                found.append(int(stat.parent.name))
    return found


def test_sigterm_and_resume_of_a_two_process_run_match_an_uninterrupted_run(tmp_path):
    steps = 16
    sets = [*TINY, f"train.steps={steps}", "train.ckpt_every=2", "train.val_every=0"]
    cfg = load_config(RunConfig, None, sets)
    trainer = Trainer(cfg, tmp_path / "whole", scene_source(cfg), CPU)  # 1 process, no stop
    trainer.fit()
    run = tmp_path / "stopped"
    cmd = [sys.executable, "-m", "autoint_cli.torchrun", "--standalone", "--nproc_per_node=2"]
    cmd += ["-m", "autoint_cli", "train", "--run-dir", str(run)]
    cmd += [arg for s in sets for arg in ("--set", s)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    launcher = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while latest_checkpoint(run) is None and launcher.poll() is None:
        assert time.monotonic() < deadline, "no checkpoint within 2 minutes"
        time.sleep(0.02)
    # as SLURM preempting the job step: SIGTERM to every process (launcher and workers); the
    # launcher forwards another to each worker: repeated SIGTERMs are one stop request
    workers = _children(launcher.pid)
    assert len(workers) == 2
    for pid in [launcher.pid, *workers]:
        os.kill(pid, signal.SIGTERM)
    _, err = launcher.communicate(timeout=120)
    stopped = _checkpoint_step(run)
    assert launcher.returncode == 128 + signal.SIGTERM, err  # stopped, resumable
    assert 2 <= stopped < steps, err
    # rank 0 alone reports, once; no rank crashed on the way out
    said = " ".join(err.split())  # rich wraps long lines
    assert said.count(f"SIGTERM: saved checkpoint at step {stopped} in {run};") == 1, err
    assert "autoint: stopped by SIGTERM" in err and "Traceback" not in err, err
    for crash in ("IndexError", "autoint: error", "Connection closed", "KeyboardInterrupt"):
        assert crash not in err, err
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"resuming {run} at step {stopped}/{steps}" in " ".join(done.stderr.split())
    final = torch.load(latest_checkpoint(run), weights_only=True)
    assert final["step"] == steps
    diff = max_diff(trainer.model.state_dict(), final["model"])
    print(f"stopped at step {stopped}, resumed: max |Δparam| vs uninterrupted = {diff:.3g}")
    assert diff <= TOL
    # rank 0 alone logged: one log.csv row per step, none twice
    assert [row["step"] for row in read_log(run / "log.csv")] == list(range(1, steps + 1))
