"""Training logs in the run folder: ``log.csv`` (always), ``loss.png`` at the end of training,
and TensorBoard event files in ``tensorboard/`` when the ``tensorboard`` package is installed
(``pip install autoint[tensorboard]``).

The CSV has one row per logged step (``train.log_every``) and survives resuming: rows beyond the
checkpoint a run resumes from were trained again, so they are dropped before new ones are
appended, and every step appears once.

Example::

    log = TrainLog(run_dir, resume_step=trainer.step)
    trainer.fit(on_log=lambda s: log.step(s, trainer.train_seconds))
    log.close()  # writes loss.png
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from ..fileio import save_figure, write_text

LOG_NAME = "log.csv"
PLOT_NAME = "loss.png"
COLUMNS = ("step", "loss", "psnr", "rays_per_second", "lr", "wall_seconds")


def read_log(path: Path) -> list[dict[str, float]]:
    """The rows of a ``log.csv`` as floats (``step`` as int); [] when there is none."""
    if not Path(path).is_file():
        return []
    with open(path, encoding="utf-8", newline="") as f:
        rows = list(csv.DictReader(f))
    return [{k: int(r[k]) if k == "step" else float(r[k]) for k in COLUMNS} for r in rows]


class TrainLog:
    """Appends the trainer's `StepLog` records to ``<run_dir>/log.csv`` (and TensorBoard)."""

    def __init__(self, run_dir: str | Path, resume_step: int = 0, tensorboard: bool = True):
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOG_NAME
        kept = [r for r in read_log(self.path) if r["step"] <= resume_step]
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(kept)
        write_text(self.path, buf.getvalue())  # atomic: a crash here keeps the old log
        # Kept open for the whole run (appended per row); closed by close().
        self._file = open(self.path, "a", encoding="utf-8", newline="")  # noqa: SIM115
        self._csv = csv.DictWriter(self._file, fieldnames=COLUMNS, lineterminator="\n")
        self.board = (
            _summary_writer(self.run_dir / "tensorboard", resume_step) if tensorboard else None
        )

    def step(self, log, wall_seconds: float) -> None:
        """Record one `StepLog` (``wall_seconds``: training wall-clock so far, over resumes)."""
        row = {
            "step": log.step,
            "loss": log.loss,
            "psnr": log.psnr,
            "rays_per_second": log.rays_per_second,
            "lr": log.lr,
            "wall_seconds": wall_seconds,
        }
        self._csv.writerow({k: repr(v) if isinstance(v, float) else v for k, v in row.items()})
        self._file.flush()  # a killed run keeps its log up to the last row
        if self.board is not None:
            for key in ("loss", "psnr", "rays_per_second", "lr"):
                self.board.add_scalar(f"train/{key}", row[key], log.step)

    def validation(self, record: dict) -> None:
        """Record a validation result (``{"step", "val_psnr", ...}``) in TensorBoard."""
        if self.board is not None:
            self.board.add_scalar("val/psnr", record["val_psnr"], record["step"])

    def close(self, plot: bool = True) -> None:
        """Close the files and (``plot``) draw ``loss.png`` from the whole CSV."""
        self._file.close()
        if self.board is not None:
            self.board.close()
        if plot:
            plot_log(read_log(self.path), self.run_dir / PLOT_NAME)


def _summary_writer(folder: Path, resume_step: int):
    """A TensorBoard writer that drops events after ``resume_step``; None without tensorboard."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # torch's writer needs the tensorboard package
        return None
    return SummaryWriter(log_dir=str(folder), purge_step=resume_step + 1 if resume_step else None)


def plot_log(rows: list[dict[str, float]], path: Path) -> None:
    """Training loss (log scale) and PSNR against the step, as a PNG; nothing without rows."""
    if not rows:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["step"] for r in rows]
    fig, (ax_loss, ax_psnr) = plt.subplots(1, 2, figsize=(9, 3.2))
    ax_loss.plot(steps, [max(r["loss"], 1e-12) for r in rows], lw=1)
    ax_loss.set(xlabel="step", ylabel="loss (MSE)", yscale="log", title="training loss")
    ax_psnr.plot(steps, [r["psnr"] if math.isfinite(r["psnr"]) else math.nan for r in rows], lw=1)
    ax_psnr.set(xlabel="step", ylabel="PSNR (dB)", title="training PSNR")
    for ax in (ax_loss, ax_psnr):
        ax.grid(alpha=0.3)
    save_figure(fig, path)
