"""``autoint demo``: train AutoInt on the built-in scene and render it, on whatever device is
there (CPU: a few minutes), with the ``builtin`` preset (``configs/builtin.yaml``)."""

from __future__ import annotations

from rich.console import Console
from rich.table import Table

from ..metrics import metrics
from ..presets import resolve_config
from ..runs import open_run
from . import int_in
from .train import train_with_progress

#: The preset the demo trains (sized for a 2-core CPU: ~3 minutes reach ~28 dB).
PRESET = "builtin"


def register(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="train and render AutoInt on the built-in scene",
        description="Train AutoInt on the built-in procedural scene with the builtin preset "
        "(CPU: a few minutes), render its test views and orbit video, and print the test-view "
        "PSNR/SSIM. Re-running resumes the run folder.",
    )
    p.add_argument("--steps", type=int_in(1), help="training steps (default: the preset's, 1500)")
    p.add_argument("--run-dir", default="runs/demo", help="run folder (resumed if it exists)")
    p.add_argument("--device", help="auto, cpu, cuda, cuda:k or mps (default: the preset's, auto)")
    p.set_defaults(func=run)


def run(args) -> int:
    console = Console(stderr=True)
    overrides = ["name=demo"] + ([f"train.steps={args.steps}"] if args.steps else [])
    overrides += [f"device={args.device}"] if args.device else []
    run_ = open_run(args.run_dir)
    train_with_progress(run_, console, resolve_config(PRESET), overrides)
    (test,) = run_.evaluate("test", save_float=True)  # every registered metric but LPIPS
    path = run_.render("path")
    s, scene = test.stats, test.scene
    shown = [m for m in metrics() if scene.values.get(m.name) is not None]
    table = Table(
        title=f"AutoInt on the built-in scene: {s['views']} test views, "
        f"{s['width']}×{s['height']}, white background"
    )
    for col in ("N", *(m.header for m in shown), "network evals/ray", "ms/frame", "device"):
        table.add_column(col, justify="right")
    table.add_row(
        str(s["n_sections"]),
        *(f"{scene.values[m.name]:.{m.digits}f}" for m in shown),
        str(s["evals_per_ray"]),
        f"{s['ms_per_frame_mean']:.1f}",
        s["device"],
    )
    Console().print(table)
    console.print(f"renders: {test.result.folder}  video: {path.folder / 'video.mp4'}")
    return 0
