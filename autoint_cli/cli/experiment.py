"""``autoint experiment NAME [CONFIG] [--set k=v ...] [--out DIR] [--device auto]``.

Runs one of the supplement's experiments (`autoint_cli.experiments`), prints its metric tables
and writes ``metrics.json``, ``figure.png`` and the resolved ``config.yaml`` to the out dir.
Without CONFIG the experiment's built-in defaults are used (``configs/experiments/NAME.yaml``
holds the same values, documented).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict

import torch
from rich.console import Console
from rich.table import Table

from ..config import dump_config, load_config
from ..device import pick_device
from ..errors import UserError
from ..experiments import EXPERIMENTS, load
from ..fileio import write_json, write_text
from ..presets import resolve_config
from ..progress import Progress
from ..stamps import stamps
from . import add_set_argument, int_in


def register(sub) -> None:
    p = sub.add_parser(
        "experiment",
        help="run a supplement experiment (1d, antiderivative, multivar, ct)",
        description=__doc__.split("\n\n")[1],
    )
    p.add_argument("name", choices=list(EXPERIMENTS), help="which experiment")
    p.add_argument(
        "config", nargs="?", help="YAML config or preset, e.g. experiments/1d (default: built-in)"
    )
    add_set_argument(p, "override a config value, e.g. --set steps=500")
    p.add_argument("--out", help="output folder (default: runs/experiments/NAME)")
    p.add_argument("--device", default="auto", help="auto, cpu, cuda, cuda:k or mps")
    p.add_argument(
        "--threads",
        type=int_in(0, 4 * (os.cpu_count() or 1)),
        default=0,
        help="CPU threads for torch (0: torch's choice; 1 is often fastest for these small "
        "networks, and much faster on a busy machine)",
    )
    p.set_defaults(func=run)


def _json_safe(obj):
    """Metrics as strict JSON: non-finite floats become null."""
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def run(args) -> int:
    console = Console(width=max(Console().width, 110))  # metric tables are wide
    module = load(args.name)
    cfg = load_config(module.Config, resolve_config(args.config), args.overrides)
    device = pick_device(args.device)
    if args.threads < 0:
        raise UserError(f"--threads: expected a count >= 0, got {args.threads}")
    if args.threads:
        torch.set_num_threads(args.threads)
    out = args.out or os.path.join("runs", "experiments", args.name)
    here = os.path.abspath(out)
    while not os.path.exists(here):  # the nearest existing folder of OUT must be a folder
        here = os.path.dirname(here)
    if not os.path.isdir(here):
        raise UserError(f"--out {out}: {here} is a file, not a folder")
    console.print(f"[bold]autoint experiment {args.name}[/] on {device} → {out}")
    start = time.perf_counter()
    bar: Progress | None = None

    def progress(step: int, total: int, status: str) -> None:
        """The experiment's ``progress(step, total, status)`` on the one progress display."""
        nonlocal bar
        if bar is None:
            bar = Progress(args.name, total, "steps")
        elif total != bar.total:
            bar.add_total(total - bar.total)
        bar.update(step, status)

    try:
        result = module.run(cfg, device, progress)
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - start
    for title, header, rows in module.tables(result):
        table = Table(title=title)
        for i, col in enumerate(header):
            table.add_column(col, justify="left" if i == 0 else "right")
        for row in rows:
            table.add_row(*row)
        console.print(table)
    os.makedirs(out, exist_ok=True)
    metrics = {k: v for k, v in result.items() if k != "arrays"}
    metrics.update(experiment=args.name, device=str(device), seconds=seconds, config=asdict(cfg))
    metrics["stamps"] = stamps(device, cfg.seed)
    write_json(os.path.join(out, "metrics.json"), _json_safe(metrics))
    write_text(os.path.join(out, "config.yaml"), dump_config(cfg))
    module.plot(result, os.path.join(out, "figure.png"))
    console.print(f"done in {seconds:.1f} s; wrote metrics.json, figure.png, config.yaml to {out}")
    return 0
