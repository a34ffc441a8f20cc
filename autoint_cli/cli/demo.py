"""``autoint demo``: the built-in demonstration (for now: 1-D automatic integration)."""

from __future__ import annotations

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from ..device import pick_device
from ..experiments import integral_1d


def register(sub) -> None:
    p = sub.add_parser("demo", help="fit a grad network to a known f and check its integrals")
    p.add_argument("--steps", type=int, default=integral_1d.Integral1DConfig.steps)
    p.add_argument("--device", default="auto", help="auto, cpu, cuda, cuda:k or mps")
    p.set_defaults(func=run)


def run(args) -> int:
    console = Console()
    cfg = integral_1d.Integral1DConfig(steps=args.steps)
    device = pick_device(args.device)
    console.print(
        f"[bold]AutoInt 1-D demo[/] on {device}: fitting ∂Φ/∂x to "
        "f(x) = 0.1x⁵ − 0.2x⁴ + 0.2x³ − 0.4x² + 0.1x on [−1, 2]"
    )
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[loss]}"),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    ) as bar:
        task = bar.add_task("training", total=cfg.steps, loss="")

        def progress(step, total, status):
            if step % 25 == 0 or step == total:
                bar.update(task, completed=step, loss=status)

        result = integral_1d.run(cfg, device, progress)
    table = Table(title=f"Φ(b) − Φ(a) vs F(b) − F(a) over {cfg.intervals} random intervals")
    table.add_column("network")
    for col in ("mean |error|", "max |error|", "relative RMSE", "mean |∂Φ/∂x − f|"):
        table.add_column(col, justify="right")
    for name in ("untrained", "trained"):
        m = result[name]
        table.add_row(
            name,
            f"{m['integral_mae']:.2e}",
            f"{m['integral_max_error']:.2e}",
            f"{m['integral_relative_rmse']:.2e}",
            f"{m['grad_mae']:.2e}",
        )
    console.print(table)
    console.print(f"trained in {result['train_seconds']:.1f} s")
    return 0
