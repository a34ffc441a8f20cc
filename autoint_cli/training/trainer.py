"""The optimisation loop: grad-mode rendering of random rays, MSE to the pixel colours.

The loop is independent of file formats: it draws rays from a `RaySource` (see `sources.py`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import torch

from .. import distributed
from ..config import to_dict
from ..device import configure_matmul, make_generator, precision_context
from ..engine.ops import set_compiled_kernels
from ..errors import UserError
from ..metrics import psnr_from_mse, score_images
from ..rays import Rays
from ..render.compositing import background_rows
from ..render.model import render_rays
from ..render.registry import model_spec
from ..stamps import stamps
from .checkpoint import (
    latest_checkpoint,
    list_snapshots,
    load_latest,
    load_weights,
    non_finite,
    save_checkpoint,
    save_snapshot,
    validate_checkpoint,
)
from .config import RunConfig
from .signals import Interrupted, stop_requests

VALIDATION_METRICS = ("psnr",)  # what a validation scores (the others cost time in the budget)
PREPARE_KEY = 2**40  # `Trainer._prepare`'s ray stream: the `piece_seed` of a step never reached


class RaySource(Protocol):
    """Where training and validation rays come from."""

    background: torch.Tensor | None  # [3] colour behind the scene, None for black

    def sample(
        self, n: int, generator: torch.Generator
    ) -> tuple[Rays, torch.Tensor, torch.Tensor | None]:
        """``n`` random training rays, their colours [n, 3] and the background they were
        composited on ([3], [n, 3] or None: black)."""

    def view(self, split: str, index: int) -> tuple[Rays, torch.Tensor]:
        """All rays of one view (row-major) and its image [H, W, 3]."""

    def num_views(self, split: str) -> int: ...

    def to(self, device: torch.device) -> RaySource:
        """Build training rays on ``device`` from now on; returns the source."""


@dataclass
class StepLog:
    step: int
    loss: float  # the training loss: sum of the MSEs of the colour outputs + extra terms
    psnr: float  # PSNR of the rendered colour (``rgb``) alone
    rays_per_second: float
    lr: float


def build_model(cfg: RunConfig) -> torch.nn.Module:
    """The run's model (``cfg.model`` looked up in `render.registry`), untrained."""
    return model_spec(cfg.model).model(cfg)


def _lr_lambda(cfg: RunConfig) -> Callable[[int], float]:
    horizon = cfg.train.lr_decay_steps or cfg.train.steps
    gamma = cfg.train.lr_decay_gamma
    return lambda step: gamma ** min(step / horizon, 1.0)


class Trainer:
    """Owns the model, optimiser and scheduler of one run folder; resumes from its latest
    checkpoint automatically."""

    def __init__(self, cfg: RunConfig, run_dir, source: RaySource, device: torch.device):
        self.cfg, self.run_dir, self.source, self.device = cfg, run_dir, source.to(device), device
        self._snapshots: int | None = None  # snapshots written (`train.snapshots`)
        torch.manual_seed(cfg.train.seed)
        configure_matmul(device)
        self.model = build_model(cfg).to(device)
        set_compiled_kernels(self.model, cfg.train.fused_kernels)  # its jet blocks, explicitly
        spec = model_spec(cfg.model)
        fp32 = cfg  # validation: as trained, in fp32 (a model with a precision key: AutoInt)
        if hasattr(cfg.render, "precision"):
            fp32 = dataclasses.replace(
                cfg, render=dataclasses.replace(cfg.render, precision="fp32")
            )
        self.render_options = spec.options(fp32)
        self.pieces = distributed.batch_pieces(cfg.train.rays_per_step, cfg.train.chunk)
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
        self.val_images = None  # the latest validation's first view (rank 0), see `validate`
        self.cpu_seconds = 0.0  # this process's CPU time in `fit` (all its threads)
        # Loaded onto the CPU: load_state_dict moves model and optimiser state to the model's
        # device; the RNG states stay CPU tensors.
        path, state, self.notes = load_latest(run_dir, map_location="cpu")
        if state is not None:
            self._restore(path, state)
        else:
            self._prepare()
        # under torchrun: DDP (forward = render_train); every rank restored the same state
        self.ddp = distributed.wrap(self.model, device)

    def _prepare(self) -> None:
        """A fresh run: a model with ``prepare_training(sample)`` (the grid sampler: its box) may
        draw ``sample(n)`` training rays from a stream of their own (the same on every rank; the
        training stream is untouched); a model that needs none draws none."""
        prepare = getattr(self.model, "prepare_training", None)
        if prepare is not None:
            seed = distributed.piece_seed(self.cfg.train.seed, PREPARE_KEY, 0)
            stream = make_generator(self.device, seed)
            with torch.no_grad():
                prepare(lambda n: self.source.sample(n, stream)[0])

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
        validate_checkpoint(
            path, state, to_dict(self.cfg), self.device, resume=True
        )  # every field, first
        load_weights(self.model, state["model"], path)
        load_weights(self.opt, state["optimizer"], path, "optimiser")
        load_weights(self.sched, state["scheduler"], path, "scheduler")
        self.generator.set_state(state["generator"])
        load_weights(self.scaler, state.get("scaler", {}), path, "gradient scaler")
        torch.set_rng_state(state["torch_rng"])
        self.history = state.get("history", [])
        self.train_seconds = float(state.get("train_seconds", 0.0))
        self.cpu_seconds = float(state.get("train_cpu_seconds", 0.0))
        self.step = state["step"]

    def save(self) -> None:
        """Checkpoint the current step (rank 0 writes; every rank holds the same weights, so
        every rank checks them); diverged (non-finite) weights are never saved."""
        bad = non_finite(self.model.state_dict())
        if bad:
            raise self.diverged(f"non-finite parameters in {bad[0]}")
        if distributed.is_main():
            save_checkpoint(self.run_dir, self.step, self.state(), self.cfg.train.keep_checkpoints)

    # -- one step -----------------------------------------------------------------------------
    def train_step(self) -> StepLog:
        """One optimiser step on ``train.rays_per_step`` rays (the global batch under torchrun:
        every rank draws the same rays and renders its `distributed.batch_pieces` of them)."""
        tc = self.cfg.train
        t0 = time.perf_counter()
        rays, target, bg = self.source.sample(tc.rays_per_step, self.generator)  # on self.device
        self.opt.zero_grad(set_to_none=True)
        # Each rank's loss is scaled by the world size: DDP averages gradients over ranks, so
        # the step's gradient is that of the mean loss over the whole global batch.
        weight = distributed.world_size() / len(rays)
        sums = 0.0  # [2] float64: Σ loss × rays and Σ MSE(rgb) × rays, accumulated on device
        for i, (a, b) in enumerate(self.pieces):
            # the piece's jitter: its own stream, the same whichever rank renders it
            jitter = make_generator(self.device, distributed.piece_seed(tc.seed, self.step, a))
            with distributed.no_sync(self.ddp, sync=i == len(self.pieces) - 1):
                with precision_context(self.device, tc.precision):
                    piece_bg = background_rows(bg, slice(a, b))
                    out = self.ddp(rays[a:b], piece_bg, jitter)  # forward = render_train
                tgt = target[a:b]
                mses = [(c.float() - tgt).pow(2).mean() for c in out.colors.values()]
                loss = sum([*mses, *out.losses.values()])  # extra terms come weighted
                self.scaler.scale(loss * (b - a) * weight).backward()  # accumulate over pieces
            sums = sums + torch.stack([loss.detach(), mses[0].detach()]).double() * (b - a)
        sums = distributed.all_sum(sums)
        self.scaler.step(self.opt)
        self.scaler.update()
        self.sched.step()
        after_step = getattr(self.model, "after_step", None)  # e.g. the grid sampler's update
        if after_step is not None:
            after_step(distributed.all_max_)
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

    def validate(self, stop: list[int] | None = None) -> dict | None:
        """Integral-mode PSNR on the first ``val_views`` validation views (split across the
        ranks under torchrun): the registered ``psnr`` metric of each view (what evaluations
        report, `autoint_cli.metrics`), combined over the views by its mean. ``stop``:
        `stop_requests`' list; in a single process a stop request abandons the validation
        between two views (None is returned, nothing recorded); under torchrun every rank
        finishes it (they meet in one all-reduce)."""
        self.model.eval()
        scores = []
        split = "val" if self.source.num_views("val") else "test"
        bg = self.source.background
        n_views = min(self.cfg.data.val_views, self.source.num_views(split))
        for i in distributed.shard(range(n_views)):
            if stop and not distributed.active():
                self.model.train()
                return None
            rays, image = self.source.view(split, i)
            out = render_rays(
                self.model,
                rays.to(self.device),
                None if bg is None else bg.to(self.device),
                self.cfg.render.chunk,
                self.render_options,
            )
            pred = out.rgb.clamp(0, 1).cpu().view(image.shape).numpy()
            scores.append(score_images(pred, image.numpy(), names=VALIDATION_METRICS)["psnr"])
            if i == 0:  # for the logs' images: (prediction, ground truth) [H, W, 3]
                self.val_images = (pred, image.numpy())
        self.model.train()
        # the mean over every rank's views (`mean_over_views`: ∞ stays ∞)
        total = distributed.all_sum(torch.tensor([sum(scores), len(scores)], dtype=torch.float64))
        count = int(total[1])
        val_psnr = float(total[0]) / max(count, 1)
        record = {"step": self.step, "val_psnr": val_psnr, "val_views": count}
        self.history.append(record)
        return record

    def diverged(self, what: str) -> UserError:
        """The error for non-finite losses or weights. The scene was checked finite and its
        poses proper at load, so the optimisation is the likely cause: fp16's range, else the
        learning rate."""
        kept = latest_checkpoint(self.run_dir)
        lr = self.cfg.train.lr
        advice = f"try a lower train.lr (now {lr:g})"
        if self.cfg.train.precision == "fp16":
            advice = f"try train.precision=bf16 or fp32, or a lower train.lr (now {lr:g})"
        penalty = getattr(getattr(self.cfg, "field", None), "negative_penalty", 0.0)
        if penalty > 1.0:  # a loss term weighted far above the colour loss: blame it first
            advice = f"try a lower field.negative_penalty (now {penalty:g}) or train.lr ({lr:g})"
        return UserError(
            f"{self.run_dir}: training diverged at step {self.step} ({what}); not saved, "
            f"kept {kept.name if kept else 'no checkpoint'}; {advice}"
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
        non-finite weights at a checkpoint raise a `UserError` and save nothing. Under torchrun
        every rank takes the same decisions: the loss is the global one, and after each step
        the ranks agree (a small all-reduce) on stopping for a signal or the time budget."""
        tc = self.cfg.train
        clock, cpu = time.perf_counter(), time.process_time()

        def tick() -> None:
            nonlocal clock, cpu
            now, now_cpu = time.perf_counter(), time.process_time()
            self.train_seconds += now - clock
            self.cpu_seconds += now_cpu - cpu
            clock, cpu = now, now_cpu

        with stop_requests() as stop:
            # the budget spent so far comes from the one checkpoint: the same on every rank
            signum, late = 0, self.out_of_time()
            while self.step < tc.steps and not late and not signum:
                log = self.train_step()
                tick()
                if not math.isfinite(log.loss):
                    raise self.diverged(f"loss {log.loss}")
                _, late = self._agree_to_stop(stop)  # ranks skip or run the same work below
                last = log.step == tc.steps or late
                if on_log and (log.step % tc.log_every == 0 or last):
                    on_log(log)
                if tc.val_every and self.step % tc.val_every == 0 and not last:
                    record = self.validate()
                    if on_val:
                        on_val(record)
                if self.step % tc.ckpt_every == 0 and not last:
                    tick()
                    self.save()
                if self._snapshot_due() and not last:
                    tick()
                    self.save_snapshot()
                    clock, cpu = time.perf_counter(), time.process_time()  # not charged
                signum, late = self._agree_to_stop(stop)  # a signal during the above included
            tick()
            if signum:
                self.save()
                raise Interrupted(signum, self.step)
            stopped = {"step": self.step, "stopped": "max_minutes"}
            if self.step < tc.steps and self.history[-1:] != [stopped]:
                self.history.append(stopped)
            # the final validation is inside the stop handler too: a stop during it (a slow
            # render) keeps every trained step, and the resume validates again
            record = self.validate(stop) if tc.val_every else None
            if on_val and record:
                on_val(record)
            tick()
            self.save()
            signum, _ = self._agree_to_stop(stop)
            if signum and record is None and tc.val_every:
                raise Interrupted(signum, self.step)

    def _snapshot_due(self) -> bool:
        """Whether the budget's next share for a snapshot (`train.snapshots`) is spent; the
        last share is the final checkpoint. The spent time is the same on every rank (each
        rank's clock is maximised only for stopping), so rank 0 decides and writes alone."""
        tc = self.cfg.train
        if not (tc.snapshots and tc.max_minutes) or not distributed.is_main():
            return False
        if self._snapshots is None:  # a resumed run: those it wrote before
            self._snapshots = len(list_snapshots(self.run_dir))
        share = (self._snapshots + 1) / tc.snapshots
        due = self.spent_seconds >= share * 60.0 * tc.max_minutes
        return self._snapshots + 1 < tc.snapshots and due

    def save_snapshot(self) -> None:
        """The weights now as the next snapshot (rank 0; see `_snapshot_due`)."""
        self._snapshots = (self._snapshots or 0) + 1
        save_snapshot(self.run_dir, self._snapshots, self.step, self.state())

    def _agree_to_stop(self, stop: list[int]) -> tuple[int, bool]:
        """(signal number or 0, out of time): this rank's view, maximised over all ranks (a
        rank's clock or signal stops every rank at the same step; none waits alone)."""
        signum, late = distributed.all_max([stop[0] if stop else 0, float(self.out_of_time())])
        return int(signum), bool(late)
