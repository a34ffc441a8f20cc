"""The optimisation loop: grad-mode rendering of random rays, MSE to the pixel colours.

The loop is independent of file formats: it draws rays from a `RaySource` (see `sources.py`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import torch

from ..config import to_dict
from ..engine.ops import set_compiled_kernels
from ..metrics.quality import psnr_from_mse
from ..render.field import RadianceField, Rays
from ..render.nerf import Nerf
from .checkpoint import latest_checkpoint, load_checkpoint, save_checkpoint
from .config import RunConfig


class RaySource(Protocol):
    """Where training and validation rays come from."""

    background: torch.Tensor | None  # [3] colour behind the scene, None for black

    def sample(self, n: int, generator: torch.Generator) -> tuple[Rays, torch.Tensor]:
        """``n`` random training rays and their colours [n, 3]."""

    def view(self, split: str, index: int) -> tuple[Rays, torch.Tensor]:
        """All rays of one view (row-major) and its image [H, W, 3]."""

    def num_views(self, split: str) -> int: ...


@dataclass
class StepLog:
    step: int
    loss: float  # the training loss: sum of the MSEs of the LOSS_KEYS outputs
    psnr: float  # PSNR of the rendered colour (``rgb``) alone
    rays_per_second: float
    lr: float


#: Colour outputs of ``render_train`` that enter the loss (sum of their MSEs) when present:
#: ``rgb`` always, ``rgb_coarse`` for NeRF's coarse network.
LOSS_KEYS = ("rgb", "rgb_coarse")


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
        self.cfg, self.run_dir, self.source, self.device = cfg, run_dir, source, device
        torch.manual_seed(cfg.train.seed)
        set_compiled_kernels(cfg.train.fused_kernels)
        self.model = build_field(cfg).to(device)
        groups = getattr(self.model, "param_groups", None)  # per-module learning rates
        params = groups(cfg.train.lr) if groups else self.model.parameters()
        self.opt = torch.optim.Adam(params, lr=cfg.train.lr)
        self.sched = torch.optim.lr_scheduler.LambdaLR(self.opt, _lr_lambda(cfg))
        self.generator = torch.Generator().manual_seed(cfg.train.seed)
        self.step = 0
        self.history: list[dict] = []
        self.train_seconds = 0.0  # wall-clock spent in `fit` (steps, validation, checkpoints)
        ckpt = latest_checkpoint(run_dir)
        if ckpt is not None:
            self._restore(load_checkpoint(ckpt, map_location=device))

    # -- state --------------------------------------------------------------------------------
    def state(self) -> dict:
        return {
            "model": self.model.state_dict(),
            "optimizer": self.opt.state_dict(),
            "scheduler": self.sched.state_dict(),
            "generator": self.generator.get_state(),
            "torch_rng": torch.get_rng_state(),
            "config": to_dict(self.cfg),
            "history": self.history,
            "train_seconds": self.train_seconds,
        }

    def _restore(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.opt.load_state_dict(state["optimizer"])
        self.sched.load_state_dict(state["scheduler"])
        self.generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        self.history = state.get("history", [])
        self.train_seconds = float(state.get("train_seconds", 0.0))
        self.step = state["step"]

    def save(self) -> None:
        save_checkpoint(self.run_dir, self.step, self.state(), self.cfg.train.keep_checkpoints)

    # -- one step -----------------------------------------------------------------------------
    def train_step(self) -> StepLog:
        tc = self.cfg.train
        t0 = time.perf_counter()
        rays, target = self.source.sample(tc.rays_per_step, self.generator)
        rays, target = rays.to(self.device), target.to(self.device)
        bg = None if self.source.background is None else self.source.background.to(self.device)
        self.opt.zero_grad(set_to_none=True)
        total = fine = 0.0  # the loss (sum over LOSS_KEYS) and the MSE of rgb alone
        for i in range(0, len(rays), tc.chunk):
            chunk, tgt = rays[i : i + tc.chunk], target[i : i + tc.chunk]
            with torch.autocast(
                self.device.type, dtype=torch.bfloat16, enabled=tc.precision == "bf16"
            ):
                out = self.model.render_train(chunk, bg, self.generator)
            mses = [(out[k].float() - tgt).pow(2).mean() for k in LOSS_KEYS if k in out]
            loss = sum(mses)
            (loss * len(chunk) / len(rays)).backward()  # gradient accumulation over chunks
            total += loss.item() * len(chunk)
            fine += mses[0].item() * len(chunk)
        self.opt.step()
        self.sched.step()
        self.step += 1
        return StepLog(
            self.step,
            total / len(rays),
            psnr_from_mse(fine / len(rays)),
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

    def out_of_time(self) -> bool:
        """True once ``train.max_minutes`` of training wall-clock (over all resumes) is spent."""
        limit = self.cfg.train.max_minutes
        return bool(limit) and self.train_seconds >= 60.0 * limit

    def fit(
        self,
        on_log: Callable[[StepLog], None] | None = None,
        on_val: Callable[[dict], None] | None = None,
    ) -> None:
        """Train to ``train.steps``, or until ``train.max_minutes`` of wall-clock is spent (then
        the run stops cleanly: final validation and checkpoint as at the last step). Checkpoints
        periodically and on Ctrl-C (then re-raises)."""
        tc = self.cfg.train
        clock = time.perf_counter()

        def tick() -> None:
            nonlocal clock
            now = time.perf_counter()
            self.train_seconds += now - clock
            clock = now

        try:
            while self.step < tc.steps and not self.out_of_time():
                log = self.train_step()
                tick()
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
        except KeyboardInterrupt:
            tick()
            self.save()
            raise
        tick()
        stopped = {"step": self.step, "stopped": "max_minutes"}
        if self.step < tc.steps and self.history[-1:] != [stopped]:
            self.history.append(stopped)
        record = self.validate() if tc.val_every else None
        if on_val and record:
            on_val(record)
        self.save()
