"""``autoint train CONFIG``: train a radiance field; resumes a run folder automatically."""

from __future__ import annotations

import argparse

import torch
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from ..config import describe_fields
from ..device import keep_freed_memory, pick_device
from ..errors import UserError
from ..presets import resolve_config
from ..training import distributed
from ..training.config import RunConfig
from ..training.logs import TrainLog
from ..training.run import RESUMABLE_KEYS, note, scene_source, training_run
from ..training.trainer import Interrupted, Trainer


def register(sub) -> None:
    p = sub.add_parser(
        "train",
        help="train an AutoInt radiance field from a YAML config",
        description="Train a radiance field; re-running the command resumes the run folder.",
        epilog="config fields (in CONFIG or as --set KEY=VALUE):\n" + describe_fields(RunConfig),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "config",
        nargs="?",
        help="YAML config file or preset name, e.g. blender/lego (`autoint configs` lists them;"
        " default: the run folder's saved config.yaml, else built-in scene defaults)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. --set train.steps=500 (repeatable)",
    )
    p.add_argument(
        "--run-dir",
        help="run folder (default: runs/<name>); one with checkpoints is resumed when the "
        "config equals its saved config.yaml (changes allowed on resume: "
        f"{', '.join(RESUMABLE_KEYS)}); another config is an error",
    )
    p.add_argument(
        "--restart",
        action="store_true",
        help="delete the run folder's checkpoints, renders and eval results and train it "
        "anew from step 0 with the given config",
    )
    p.add_argument("--device", help="override the config's device (auto, cpu, cuda, mps)")
    p.set_defaults(func=run)


def run(args) -> int:
    console = Console(stderr=True)
    overrides = list(args.overrides) + ([f"device={args.device}"] if args.device else [])
    with distributed.session():
        if not distributed.is_main():  # under torchrun: rank 0 alone opens (locks) the folder
            run_ = distributed.broadcast(None)
            if run_ is None:
                raise UserError("rank 0 could not open the run folder (its error says why)")
            train_with_progress(*run_, console)
            return 0
        run_ = None
        try:
            with training_run(
                resolve_config(args.config), overrides, args.run_dir, args.restart
            ) as run_:
                distributed.broadcast(run_)
                train_with_progress(*run_, console)
        finally:
            if run_ is None:
                distributed.broadcast(None)  # the others stop instead of waiting
    return 0


def model_summary(cfg, n_sections: int | None = None) -> str:
    """One phrase naming the model: 'AutoInt N=16' or 'NeRF 64+128 samples'."""
    if cfg.model == "nerf":
        return f"NeRF {cfg.nerf.coarse_samples}+{cfg.nerf.fine_samples} samples"
    return f"AutoInt N={n_sections or cfg.field.n_sections}"


def train_with_progress(cfg, folder, resuming: bool, console: Console) -> Trainer:
    """Train the run in ``folder`` to ``cfg.train.steps`` with a progress bar (or plain log
    lines when not on a terminal), logging to ``log.csv`` (+ TensorBoard) and plotting
    ``loss.png``. SIGINT/SIGTERM save the step boundary and re-raise `Interrupted`."""
    device = pick_device(cfg.device)
    if cfg.train.threads:
        torch.set_num_threads(cfg.train.threads)
    if device.type == "cpu":
        keep_freed_memory()  # reuse activation buffers instead of page-faulting them anew
    source = scene_source(cfg)
    trainer = Trainer(cfg, folder, source, device)
    if not distributed.is_main():  # ranks > 0 train silently; rank 0 logs and saves
        trainer.fit()
        return trainer
    for text in trainer.notes:
        note(text)
    scene = source.scene
    train_log = TrainLog(folder, trainer.step)
    console.print(
        f"[bold]{'resuming' if resuming else 'training'}[/] {folder} at step "
        f"{trainer.step}/{cfg.train.steps} on {device}: {scene.format} scene "
        f"{scene.source} ({len(scene.splits['train'])} training views, "
        f"{scene.width}×{scene.height}), {model_summary(cfg)}"
        + (f", {distributed.world_size()} processes" if distributed.active() else "")
    )
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TextColumn("{task.fields[info]}"),
        TimeRemainingColumn(),
        console=console,
    ) as bar:
        task = bar.add_task("train", total=cfg.train.steps, completed=trainer.step, info="")

        def on_log(log):
            info = (
                f"loss {log.loss:.4f}  PSNR {log.psnr:.2f}  "
                f"{log.rays_per_second / 1e3:.1f}k rays/s  lr {log.lr:.1e}"
            )
            train_log.step(log, trainer.train_seconds)
            bar.update(task, completed=log.step, info=info)
            if not console.is_terminal:  # logs and batch jobs get plain lines
                bar.console.print(f"step {log.step}/{cfg.train.steps}: {info}")

        def on_val(rec):
            train_log.validation(rec)
            bar.console.print(
                f"step {rec['step']}: validation PSNR (integral renderer) "
                f"{rec['val_psnr']:.2f} dB on {rec['val_views']} view(s)"
            )

        try:
            trainer.fit(on_log, on_val)
        except Interrupted as stop:
            bar.stop()
            console.print(
                f"{stop}: saved checkpoint at step {trainer.step} in {folder}; run the same "
                "command to resume"
            )
            raise
        finally:
            train_log.close()
    if trainer.step < cfg.train.steps and trainer.out_of_time():
        console.print(
            f"stopped {folder} at step {trainer.step}: train.max_minutes="
            f"{cfg.train.max_minutes:g} spent ({trainer.spent_seconds:.0f} s, "
            f"{cfg.train.clock} clock)"
        )
    else:
        console.print(f"trained {folder} to step {trainer.step}")
    return trainer
