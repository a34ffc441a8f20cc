"""``autoint train --viewer``: the viewer of a run while it trains.

Frames are rendered in the training thread between optimiser steps, from the weights of the
step just taken, so training never runs beside a render. Rendering draws no random numbers
(training's generators are untouched: resumed runs and the CPU reference hashes stay exact)
and its wall-clock and CPU time are taken off the trainer's clocks, so ``train.max_minutes``
counts training alone on either ``train.clock``. What viser's own server thread spends on
sending frames is not taken off (a small share of a core while a browser watches).
"""

from __future__ import annotations

import time

from rich.console import Console

from ..render.registry import model_spec
from ..training.trainer import Trainer
from .server import Target, Viewer
from .serving import free_port

FRAME_EVERY = 0.5  # seconds of training between two frames


class LiveViewer:
    """Serves a `Viewer` of the trainer given to `attach`; `stop` ends it.

    Example::

        live = LiveViewer("127.0.0.1", 7007)           # the port is checked here
        run.train(..., on_start=live.attach)           # serves once training starts
        live.stop()
    """

    def __init__(self, host: str, port: int, console: Console | None = None):
        self.host, self.port = host, free_port(host, port, "--viewer-port")
        self.console = console or Console(stderr=True)
        self.viewer: Viewer | None = None
        self.last_frame = 0.0

    def attach(self, trainer: Trainer, resuming: bool = False) -> None:
        """Serve ``trainer``'s model; render between its steps (wraps its ``train_step`` and
        ``validate``)."""
        cfg, spec = trainer.cfg, model_spec(trainer.cfg.model)
        target = Target(
            trainer.model, trainer.source, trainer.device, cfg.render.chunk,
            lambda n, sampler: spec.options(cfg, n, sampler), spec.n_sections(cfg),
            spec.has_sampler(cfg), lambda: trainer.step,
            f"{trainer.run_dir.name}: {spec.label} (training)", trainer.run_dir,
        )  # fmt: skip
        self.viewer = Viewer(target, self.host, self.port)
        self.console.print(f"viewer at {self.viewer.url} (while training)", soft_wrap=True)
        step, validate = trainer.train_step, trainer.validate

        def train_step():
            log = step()
            self.between_steps(trainer, {"loss": f"{log.loss:.4f}", "PSNR": f"{log.psnr:.2f}"})
            return log

        def validated(stop=None) -> dict | None:
            record = validate(stop)  # None: a stop request abandoned it
            if record is not None:
                self.between_steps(trainer, {"validation PSNR": f"{record['val_psnr']:.2f} dB"})
            return record

        trainer.train_step, trainer.validate = train_step, validated

    def between_steps(self, trainer: Trainer, numbers: dict[str, str]) -> None:
        """Show ``numbers`` and, at most every `FRAME_EVERY` s, render the browsers' frames from
        the current weights; the time this takes is taken off the trainer's clocks."""
        wall, cpu = time.perf_counter(), time.process_time()
        viewer = self.viewer
        viewer.live.update(numbers)
        if viewer.clients and wall - self.last_frame >= FRAME_EVERY:
            viewer.changed()
            viewer.render_pending()
            self.last_frame = time.perf_counter()
        trainer.train_seconds -= time.perf_counter() - wall
        trainer.cpu_seconds -= time.process_time() - cpu

    def stop(self) -> None:
        if self.viewer is not None:
            self.viewer.stop()
