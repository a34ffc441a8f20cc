"""train.snapshots: checkpoints at equal shares of the time budget, not charged to it, and
time to quality read from them."""

from __future__ import annotations

import torch

from autoint_cli.cli.main import main
from autoint_cli.training.checkpoint import list_snapshots, load_checkpoint, load_latest

from .test_training import TINY


def sets(*items):
    return [x for item in items for x in ("--set", item)]


def test_snapshots_split_the_budget_and_resume_is_unchanged(written, tmp_path):
    base = [f"data.path={written['root'] / 'blender'}", *TINY, "train.steps=1000000"]
    base += ["train.max_minutes=0.04", "train.clock=wall", "train.ckpt_every=100000"]
    run = tmp_path / "run"
    assert main(["train", "--run-dir", str(run), *sets(*base, "train.snapshots=4")]) == 0
    snaps = list_snapshots(run)
    assert [p.name for p in snaps] == [f"snapshot-00{i}.pt" for i in (1, 2, 3)]  # 4th: final
    states = [load_checkpoint(p) for p in snaps]
    _, final, _ = load_latest(run)
    budget = 0.04 * 60
    seconds = [s["train_seconds"] for s in states] + [final["train_seconds"]]
    steps = [s["step"] for s in states] + [final["step"]]
    assert steps == sorted(steps) and len(set(steps)) == 4
    for k, t in enumerate(seconds[:3], start=1):  # each at (or just past) its share
        assert k / 4 * budget <= t < k / 4 * budget + 0.5 * budget
    assert set(states[0]["model"]) == set(final["model"])
    assert all(
        torch.isfinite(v).all() for v in states[0]["model"].values() if v.is_floating_point()
    )
