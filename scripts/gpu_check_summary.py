#!/usr/bin/env python
"""Summary of scripts/gpu_check.sh: device, it/s, rays/s, ms/frame and test PSNR of each run.

python scripts/gpu_check_summary.py RUN…   # runs trained and evaluated (RUN/eval) already
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch
import yaml

from autoint_cli.training.checkpoint import latest_checkpoint


def summary(run: Path) -> str:
    state = torch.load(latest_checkpoint(run), map_location="cpu", weights_only=True)
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    its = state["step"] / max(state["train_seconds"], 1e-9)
    metrics = json.loads((run / "eval" / "metrics.json").read_text())
    psnr = metrics["scenes"][0]["psnr"]
    stats = json.loads(next((run / "renders").glob("test*/stats.json")).read_text())
    return (
        f"| {run.name} | {state['step']} | {its:.2f} | {its * cfg['train']['rays_per_step']:.0f} "
        f"| {stats['ms_per_frame_mean']:.1f} | {psnr:.2f} |"
    )


def main() -> None:
    dev = torch.cuda.get_device_name() if torch.cuda.is_available() else "cpu"
    print(f"\n## gpu_check on {dev}")
    print("| run | steps | it/s | rays/s | ms/frame | test PSNR |")
    print("|---|---:|---:|---:|---:|---:|")
    for run in sys.argv[1:]:
        print(summary(Path(run)))


if __name__ == "__main__":
    main()
