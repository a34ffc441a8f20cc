"""Training logs in the run folder: ``log.csv`` (always), ``loss.png`` at the end of training,
and, with ``train.logger``, TensorBoard event files in ``tensorboard/`` (``tensorboard``) or a
Weights & Biases run (``wandb``; files in ``wandb/``).

The CSV has one row per logged step (``train.log_every``) with the columns `COLUMNS`:
``val_psnr`` is the validation PSNR (dB, integral renderer) on rows of a step that was
validated, and empty on the others. A validation at a step that was not logged gets a row of
its own, with only ``step`` and ``val_psnr`` filled. The CSV survives resuming: rows beyond the
checkpoint a run resumes from were trained again, so they are dropped before new ones are
appended, and every step appears once.

TensorBoard and W&B get the same scalars (``train/loss``, ``train/psnr``,
``train/rays_per_second``, ``train/lr``, ``val/psnr``) and, at each validation, the first
validation view as ``val/images``: ground truth | prediction side by side.

Example::

    log = TrainLog(run_dir, resume_step=trainer.step, logger="csv")
    trainer.fit(on_log=lambda s: log.step(s, trainer.train_seconds), on_val=log.validation)
    log.close()  # writes loss.png
"""

from __future__ import annotations

import csv
import importlib.util
import io
import math
from pathlib import Path

import numpy as np

from ..config import to_dict
from ..errors import UserError
from ..fileio import save_figure, write_text

LOG_NAME = "log.csv"
PLOT_NAME = "loss.png"
COLUMNS = ("step", "loss", "psnr", "rays_per_second", "lr", "wall_seconds", "val_psnr")
LOGGERS = ("csv", "tensorboard", "wandb")
#: the package each logger needs, and how to install it
NEEDS = {
    "tensorboard": ("tensorboard", "pip install tensorboard"),
    "wandb": ("wandb", "pip install wandb"),
}


def check_logger(name: str) -> None:
    """A one-line `UserError` when ``train.logger`` names a logger whose package is missing."""
    if name in NEEDS:
        package, install = NEEDS[name]
        if importlib.util.find_spec(package) is None:
            raise UserError(f"train.logger: {name} is not installed ({install})")


def read_log(path: Path) -> list[dict[str, float | None]]:
    """The rows of a ``log.csv`` as floats (``step`` as int); an empty cell (``val_psnr`` off
    validation rows, or a log from before that column) is None; [] when there is no log."""
    if not Path(path).is_file():
        return []
    with open(path, encoding="utf-8", newline="") as f:
        rows = list(csv.DictReader(f))

    def value(r: dict, k: str):
        x = r.get(k)
        if x is None or x == "":
            return None
        return int(x) if k == "step" else float(x)

    return [{k: value(r, k) for k in COLUMNS} for r in rows]


def _cell(v):
    return "" if v is None else (repr(v) if isinstance(v, float) else v)


class TrainLog:
    """Appends the trainer's `StepLog` records and validation records to
    ``<run_dir>/log.csv`` (and the ``logger``'s own files)."""

    def __init__(self, run_dir: str | Path, resume_step: int = 0, logger: str = "csv", config=None):
        if logger not in LOGGERS:
            raise UserError(f"train.logger: {logger!r}: one of {', '.join(LOGGERS)}")
        check_logger(logger)
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOG_NAME
        kept = [r for r in read_log(self.path) if r["step"] <= resume_step]
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows({k: _cell(v) for k, v in r.items()} for r in kept)
        write_text(self.path, buf.getvalue())  # atomic: a crash here keeps the old log
        # Kept open for the whole run (appended per row); closed by close().
        self._file = open(self.path, "a", encoding="utf-8", newline="")  # noqa: SIM115
        self._csv = csv.DictWriter(self._file, fieldnames=COLUMNS, lineterminator="\n")
        self._last: tuple[int, int, dict] | None = None  # (file offset, step, row) of the last
        self.board = None
        self.wandb = None
        if logger == "tensorboard":
            self.board = _summary_writer(self.run_dir / "tensorboard", resume_step)
        elif logger == "wandb":
            self.wandb = _wandb_run(self.run_dir, config)

    def _write(self, row: dict) -> None:
        offset = self._file.tell()
        self._csv.writerow({k: _cell(row.get(k)) for k in COLUMNS})
        self._file.flush()  # a killed run keeps its log up to the last row
        self._last = (offset, row["step"], row)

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
        self._write(row)
        scalars = {f"train/{k}": row[k] for k in ("loss", "psnr", "rays_per_second", "lr")}
        self._scalars(scalars, log.step)

    def validation(self, record: dict, images: tuple | None = None) -> None:
        """Record a validation result (``{"step", "val_psnr", ...}``): the ``val_psnr`` of
        its step's row in ``log.csv`` (the row just written for that step is rewritten with
        it; else a row of its own), ``val/psnr`` and (``images``: (prediction, ground truth)
        [H, W, 3] float in [0, 1]) ``val/images`` for TensorBoard / W&B."""
        step, value = record["step"], float(record["val_psnr"])
        if self._last is not None and self._last[1] == step:
            offset, _, row = self._last
            self._file.seek(offset)
            self._file.truncate()
            self._write({**row, "val_psnr": value})
        else:
            self._write({"step": step, "val_psnr": value})
        self._scalars({"val/psnr": value}, step)
        if images is not None:
            pred, gt = (np.clip(np.asarray(x, dtype=np.float32), 0, 1) for x in images)
            strip = np.concatenate([gt, pred], axis=1)  # ground truth | prediction
            if self.board is not None:
                self.board.add_image("val/images", strip, step, dataformats="HWC")
            if self.wandb is not None:
                import wandb

                caption = "ground truth | prediction"
                self.wandb.log({"val/images": wandb.Image(strip, caption=caption)}, step=step)

    def _scalars(self, values: dict, step: int) -> None:
        values = {k: v for k, v in values.items() if math.isfinite(v)}
        if self.board is not None:
            for key, v in values.items():
                self.board.add_scalar(key, v, step)
        if self.wandb is not None:
            self.wandb.log(values, step=step)

    def close(self, plot: bool = True) -> None:
        """Close the files and (``plot``) draw ``loss.png`` from the whole CSV."""
        self._file.close()
        if self.board is not None:
            self.board.close()
        if self.wandb is not None:
            self.wandb.finish()
        if plot:
            plot_log(read_log(self.path), self.run_dir / PLOT_NAME)


def _summary_writer(folder: Path, resume_step: int):
    """A TensorBoard writer that drops events after ``resume_step``."""
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(log_dir=str(folder), purge_step=resume_step + 1 if resume_step else None)


def _wandb_run(run_dir: Path, config):
    """A W&B run named after the run folder, resumed across `autoint train` calls (its id is
    kept in ``wandb/run_id``); the project is ``$WANDB_PROJECT`` or ``autoint``."""
    import os

    import wandb

    id_file = run_dir / "wandb" / "run_id"
    run_id = id_file.read_text().strip() if id_file.is_file() else wandb.util.generate_id()
    write_text(id_file, run_id + "\n")
    return wandb.init(
        project=os.environ.get("WANDB_PROJECT", "autoint"),
        name=run_dir.resolve().name,
        id=run_id,
        resume="allow",
        dir=str(run_dir),
        config=None if config is None else to_dict(config),
    )


def plot_log(rows: list[dict[str, float | None]], path: Path) -> None:
    """Training loss (log scale) and PSNR against the step, as a PNG, the validation PSNR
    beside the training PSNR (markers) where there is one; nothing without rows."""
    train = [r for r in rows if r["loss"] is not None]
    val = [r for r in rows if r.get("val_psnr") is not None]
    if not train and not val:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def finite(x):
        return x if x is not None and math.isfinite(x) else math.nan

    steps = [r["step"] for r in train]
    fig, (ax_loss, ax_psnr) = plt.subplots(1, 2, figsize=(9, 3.2))
    ax_loss.plot(steps, [max(r["loss"], 1e-12) for r in train], lw=1)
    ax_loss.set(xlabel="step", ylabel="loss (MSE)", yscale="log", title="training loss")
    ax_psnr.plot(steps, [finite(r["psnr"]) for r in train], lw=1, label="training (batch)")
    if val:
        ax_psnr.plot(
            [r["step"] for r in val],
            [finite(r["val_psnr"]) for r in val],
            "o-",
            ms=3,
            lw=1,
            label="validation (integral render)",
        )
        ax_psnr.legend(fontsize="small")
    ax_psnr.set(xlabel="step", ylabel="PSNR (dB)", title="PSNR")
    for ax in (ax_loss, ax_psnr):
        ax.grid(alpha=0.3)
    save_figure(fig, path)
