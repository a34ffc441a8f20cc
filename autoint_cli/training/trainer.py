"""The optimisation loop: grad-mode rendering of random rays, MSE to the pixel colours.

The loop is independent of file formats: it draws rays from a `RaySource` (see `sources.py`).
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Protocol

import torch

from ..config import to_dict
from ..device import configure_matmul, make_generator, precision_context
from ..engine.ops import set_compiled_kernels
from ..errors import UserError
from ..metrics.quality import psnr_from_mse
from ..render.field import RadianceField, Rays
from ..render.nerf import Nerf
from ..stamps import stamps
from .checkpoint import (
    check_fits,
    latest_checkpoint,
    load_latest,
    load_weights,
    non_finite,
    require_finite,
    save_checkpoint,
)
from .config import RunConfig


class RaySource(Protocol):
    """Where training and validation rays come from."""

    background: torch.Tensor | None  # [3] colour behind the scene, None for black

    def sample(self, n: int, generator: torch.Generator) -> tuple[Rays, torch.Tensor]:
        """``n`` random training rays and their colours [n, 3]."""

    def view(self, split: str, index: int) -> tuple[Rays, torch.Tensor]:
        """All rays of one view (row-major) and its image [H, W, 3]."""

    def num_views(self, split: str) -> int: ...

    def to(self, device: torch.device) -> RaySource:
        """Build training rays on ``device`` from now on; returns the source."""


@dataclass
class StepLog:
    step: int
    loss: float  # the training loss: sum of the MSEs of the LOSS_KEYS outputs
    psnr: float  # PSNR of the rendered colour (``rgb``) alone
    rays_per_second: float
    lr: float


#: Colour outputs of ``render_train`` that enter the loss (sum of their MSEs) when present:
#: ``rgb`` always, ``rgb_coarse`` for NeRF's coarse network, ``rgb_integral`` for AutoInt's
#: integral-mode loss. A ``loss_terms`` dict of already-weighted 0-dim tensors adds to the loss.
LOSS_KEYS = ("rgb", "rgb_coarse", "rgb_integral")


def build_field(cfg: RunConfig) -> torch.nn.Module:
    """The run's model: `RadianceField` (``model: autoint``) or `Nerf` (``model: nerf``).

    Models implement ``render_train(rays, background, generator)`` (the training render: a
    dict with ``rgb`` [n, 3] and optionally other `LOSS_KEYS`) and ``render(rays, background,
    n_sections, dtype, early_stop, stop_group)`` (the evaluation render: ``rgb`` [n, 3],
    ``depth`` [n], ``acc`` [n], and tensor scalars ``negative_sections``, ``evals_per_ray``
    (nominal) and ``evals_per_ray_actual`` (mean over the rays of the evaluations made))."""
    if cfg.model == "nerf":
        return Nerf(cfg.nerf)
    return RadianceField(cfg.field)


def _lr_lambda(cfg: RunConfig) -> Callable[[int], float]:
    horizon = cfg.train.lr_decay_steps or cfg.train.steps
    gamma = cfg.train.lr_decay_gamma
    return lambda step: gamma ** min(step / horizon, 1.0)


@torch.no_grad()
def render_rays(
    model: torch.nn.Module,
    rays: Rays,
    background,
    chunk: int,
    dtype: torch.dtype | None = None,
    n_sections: int | None = None,
    early_stop: float = 0.0,
    stop_group: int = 8,
) -> dict:
    """Evaluation render of any number of rays in chunks: rgb [n, 3], depth [n], acc [n], the
    total ``negative_sections``, nominal ``evals_per_ray`` and ``evals_per_ray_actual`` (the
    mean over all rays)."""
    outs, actual = [], 0.0
    for i in range(0, len(rays), chunk):
        part = rays[i : i + chunk]
        o = model.render(part, background, n_sections, dtype, early_stop, stop_group)
        outs.append(o)
        actual += float(o["evals_per_ray_actual"]) * len(part)
    return {
        "rgb": torch.cat([o["rgb"] for o in outs]),
        "depth": torch.cat([o["depth"] for o in outs]),
        "acc": torch.cat([o["acc"] for o in outs]),
        "negative_sections": int(sum(o["negative_sections"] for o in outs)),
        "evals_per_ray": int(outs[0]["evals_per_ray"]) if outs else 0,
        "evals_per_ray_actual": actual / max(len(rays), 1),
    }


class Trainer:
    """Owns the model, optimiser and scheduler of one run folder; resumes from its latest
    checkpoint automatically."""

    def __init__(self, cfg: RunConfig, run_dir, source: RaySource, device: torch.device):
        self.cfg, self.run_dir, self.source, self.device = cfg, run_dir, source.to(device), device
        torch.manual_seed(cfg.train.seed)
        set_compiled_kernels(cfg.train.fused_kernels)
        configure_matmul(device)
        self.model = build_field(cfg).to(device)
        groups = getattr(self.model, "param_groups", None)  # per-module learning rates
        params = groups(cfg.train.lr) if groups else self.model.parameters()
        self.opt = torch.optim.Adam(params, lr=cfg.train.lr)
        self.sched = torch.optim.lr_scheduler.LambdaLR(self.opt, _lr_lambda(cfg))
        # fp16 gradients underflow without loss scaling; disabled it is the identity
        self.scaler = torch.amp.GradScaler(device.type, enabled=cfg.train.precision == "fp16")
        self.generator = make_generator(device, cfg.train.seed)  # rays and samples, on device
        self.step = 0
        self.history: list[dict] = []
        self.train_seconds = 0.0  # wall-clock spent in `fit` (steps, validation, checkpoints)
        self.cpu_seconds = 0.0  # this process's CPU time in `fit` (all its threads)
        # Loaded onto the CPU: load_state_dict moves model and optimiser state to the model's
        # device; the RNG states stay CPU tensors.
        path, state, self.notes = load_latest(run_dir, map_location="cpu")
        if state is not None:
            self._restore(path, state)

    # -- state --------------------------------------------------------------------------------
    def state(self) -> dict:
        return {
            "model": self.model.state_dict(),
            "optimizer": self.opt.state_dict(),
            "scheduler": self.sched.state_dict(),
            "generator": self.generator.get_state(),
            "scaler": self.scaler.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "config": to_dict(self.cfg),
            "history": self.history,
            "train_seconds": self.train_seconds,
            "stamps": stamps(self.device, self.cfg.train.seed),
            "train_cpu_seconds": self.cpu_seconds,
        }

    def _restore(self, path, state: dict) -> None:
        check_fits(path, state, to_dict(self.cfg))
        require_finite(path, state["model"])
        load_weights(self.model, state["model"], path)
        load_weights(self.opt, state["optimizer"], path, "optimiser")
        load_weights(self.sched, state["scheduler"], path, "scheduler")
        self.generator.set_state(state["generator"])
        self.scaler.load_state_dict(state.get("scaler", {}))
        torch.set_rng_state(state["torch_rng"])
        self.history = state.get("history", [])
        self.train_seconds = float(state.get("train_seconds", 0.0))
        self.cpu_seconds = float(state.get("train_cpu_seconds", 0.0))
        self.step = state["step"]

    def save(self) -> None:
        """Checkpoint the current step; diverged (non-finite) weights are never saved."""
        bad = non_finite(self.model.state_dict())
        if bad:
            raise self.diverged(f"non-finite parameters in {bad[0]}")
        save_checkpoint(self.run_dir, self.step, self.state(), self.cfg.train.keep_checkpoints)

    # -- one step -----------------------------------------------------------------------------
    def train_step(self) -> StepLog:
        tc = self.cfg.train
        t0 = time.perf_counter()
        rays, target = self.source.sample(tc.rays_per_step, self.generator)  # on self.device
        bg = self.source.background
        self.opt.zero_grad(set_to_none=True)
        sums = 0.0  # [2] float64: Σ loss × rays and Σ MSE(rgb) × rays, accumulated on device
        for i in range(0, len(rays), tc.chunk):
            chunk, tgt = rays[i : i + tc.chunk], target[i : i + tc.chunk]
            with precision_context(self.device, tc.precision):
                out = self.model.render_train(chunk, bg, self.generator)
            mses = [(out[k].float() - tgt).pow(2).mean() for k in LOSS_KEYS if k in out]
            loss = sum(mses) + sum(out.get("loss_terms", {}).values())
            self.scaler.scale(loss * len(chunk) / len(rays)).backward()  # accumulate over chunks
            sums = sums + torch.stack([loss.detach(), mses[0].detach()]).double() * len(chunk)
        self.scaler.step(self.opt)
        self.scaler.update()
        self.sched.step()
        self.step += 1
        # the step's one device→host wait (float64 sums: the same numbers as Python floats)
        total, fine = (sums / len(rays)).cpu().tolist()
        return StepLog(
            self.step,
            total,
            psnr_from_mse(fine),
            len(rays) / (time.perf_counter() - t0),
            self.sched.get_last_lr()[0],
        )

    def validate(self) -> dict:
        """Integral-mode PSNR on the first ``val_views`` validation views."""
        self.model.eval()
        mses = []
        split = "val" if self.source.num_views("val") else "test"
        bg = self.source.background
        for i in range(min(self.cfg.data.val_views, self.source.num_views(split))):
            rays, image = self.source.view(split, i)
            out = render_rays(
                self.model,
                rays.to(self.device),
                None if bg is None else bg.to(self.device),
                self.cfg.render.chunk,
                early_stop=self.cfg.render.early_stop,
                stop_group=self.cfg.render.stop_group,
            )
            pred = out["rgb"].clamp(0, 1).cpu().view(image.shape)
            mses.append((pred - image).pow(2).mean().item())
        self.model.train()
        mse = sum(mses) / max(len(mses), 1)
        record = {"step": self.step, "val_psnr": psnr_from_mse(mse), "val_views": len(mses)}
        self.history.append(record)
        return record

    def diverged(self, what: str) -> UserError:
        kept = latest_checkpoint(self.run_dir)
        return UserError(
            f"{self.run_dir}: training diverged at step {self.step} ({what}); not saved, "
            f"kept {kept.name if kept else 'no checkpoint'}; try a lower train.lr"
        )

    @property
    def spent_seconds(self) -> float:
        """Training time over all resumes on the budget's clock (``train.clock``): wall-clock,
        or CPU time, which on a shared machine does not count the time other processes took."""
        return self.cpu_seconds if self.cfg.train.clock == "cpu" else self.train_seconds

    def out_of_time(self) -> bool:
        """True once ``train.max_minutes`` of training time (``train.clock``) is spent."""
        limit = self.cfg.train.max_minutes
        return bool(limit) and self.spent_seconds >= 60.0 * limit

    def fit(
        self,
        on_log: Callable[[StepLog], None] | None = None,
        on_val: Callable[[dict], None] | None = None,
    ) -> None:
        """Train to ``train.steps``, or until ``train.max_minutes`` of time is spent (then
        the run stops cleanly: final validation and checkpoint as at the last step). Checkpoints
        periodically. SIGINT/SIGTERM stop at the next step boundary with a checkpoint and raise
        `Interrupted` (resuming is then bit-identical to not stopping); a non-finite loss or
        non-finite weights at a checkpoint raise a `UserError` and save nothing."""
        tc = self.cfg.train
        clock, cpu = time.perf_counter(), time.process_time()

        def tick() -> None:
            nonlocal clock, cpu
            now, now_cpu = time.perf_counter(), time.process_time()
            self.train_seconds += now - clock
            self.cpu_seconds += now_cpu - cpu
            clock, cpu = now, now_cpu

        with stop_requests() as stop:
            while self.step < tc.steps and not self.out_of_time() and not stop:
                log = self.train_step()
                tick()
                if not math.isfinite(log.loss):
                    raise self.diverged(f"loss {log.loss}")
                last = log.step == tc.steps or self.out_of_time()
                if on_log and (log.step % tc.log_every == 0 or last):
                    on_log(log)
                if tc.val_every and self.step % tc.val_every == 0 and not last:
                    record = self.validate()
                    if on_val:
                        on_val(record)
                if self.step % tc.ckpt_every == 0 and not last:
                    tick()
                    self.save()
            tick()
            if stop:
                self.save()
                raise Interrupted(stop[0])
        stopped = {"step": self.step, "stopped": "max_minutes"}
        if self.step < tc.steps and self.history[-1:] != [stopped]:
            self.history.append(stopped)
        record = self.validate() if tc.val_every else None
        if on_val and record:
            on_val(record)
        self.save()


class Interrupted(KeyboardInterrupt):
    """`Trainer.fit` stopped on a signal (``signum``) after checkpointing a step boundary."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextlib.contextmanager
def stop_requests() -> Iterator[list[int]]:
    """Yield a list that SIGINT and SIGTERM append their number to instead of interrupting (the
    training loop polls it between steps); a second signal raises KeyboardInterrupt at once."""
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received  # signal handlers can only be set from the main thread
        return

    def request(signum, frame) -> None:
        if received:
            raise KeyboardInterrupt
        received.append(signum)

    previous = {s: signal.signal(s, request) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield received
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
