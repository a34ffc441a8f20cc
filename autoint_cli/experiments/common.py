"""Helpers shared by the experiments: optimisation, figures, table cells (PSNR:
`autoint_cli.metrics.psnr` with a ``data_range``)."""

from __future__ import annotations

from collections.abc import Callable

import torch

from ..config import ConfigValueError

# (title, header, rows): a metric table as strings, rendered by the CLI with rich.
Table = tuple[str, list[str], list[list[str]]]
ReportStep = Callable[[int, int, str], None] | None  # progress(step, total, status)


def adam_cosine(params, lr: float, steps: int) -> tuple[torch.optim.Optimizer, object]:
    """Adam with the learning rate cosine-decayed to 1 % over ``steps``."""
    opt = torch.optim.Adam(params, lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(steps, 1), eta_min=lr * 0.01)
    return opt, sched


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend (works headless, in threads)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def e(x: float) -> str:
    """A table cell in scientific notation."""
    return f"{x:.2e}"


def positive(obj, *names: str) -> None:
    """Raise `ConfigValueError` naming the first of ``names`` that is not > 0."""

    for name in names:
        if not getattr(obj, name) > 0:
            raise ConfigValueError(name, f"must be > 0, got {getattr(obj, name)!r}")
