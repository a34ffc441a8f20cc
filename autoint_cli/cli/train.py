"""``autoint train CONFIG``: train a radiance field; resumes a run folder automatically."""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console

from .. import distributed
from ..errors import UserError
from ..presets import resolve_config
from ..progress import Progress
from ..render.registry import model_spec
from ..runs import Run, open_run
from ..training.config import describe_run_config
from ..training.run import RESUMABLE_KEYS
from ..training.signals import Interrupted
from ..training.trainer import Trainer
from . import add_set_argument


def register(sub) -> None:
    p = sub.add_parser(
        "train",
        help="train an AutoInt radiance field from a YAML config",
        description="Train a radiance field; re-running the command resumes the run folder.",
        epilog="config fields (in CONFIG or as --set KEY=VALUE):\n" + describe_run_config(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "config",
        nargs="?",
        help="YAML config file or preset name, e.g. blender/lego (`autoint configs` lists them;"
        " default: the run folder's saved config.yaml, else built-in scene defaults)",
    )
    add_set_argument(p, "override a config value, e.g. --set train.steps=500")
    p.add_argument(
        "--data",
        metavar="PATH",
        help="the scene folder: --set data.path=PATH, and name=<PATH's folder name> unless "
        "--set name=... is given (e.g. --data datasets/nerf_synthetic/chair; default: the "
        "config's data.path)",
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
    p.add_argument(
        "--device",
        help="override the config's device: auto, cpu, cuda, cuda:k or mps (default: the "
        "config's device)",
    )
    p.add_argument(
        "--viewer",
        action="store_true",
        help="serve `autoint view`'s web viewer of the run while it trains, on 127.0.0.1 "
        "(needs the viewer extra)",
    )
    p.add_argument("--viewer-port", type=int, default=7007, help="the viewer's port (0: any)")
    p.set_defaults(func=run)


def run(args) -> int:
    console = Console(stderr=True)
    overrides = data_overrides(args.data) + list(args.overrides)
    overrides += [f"device={args.device}"] if args.device else []
    live = live_viewer(args.viewer_port, console) if args.viewer else None
    try:
        with distributed.session():  # under torchrun: join the process group for the command
            run_ = open_run(args.run_dir)
            train_with_progress(
                run_, console, resolve_config(args.config), overrides, args.restart,
                None if live is None else live.attach,
            )  # fmt: skip
    finally:
        if live is not None:
            live.stop()
    return 0


def training_progress(trainer: Trainer, console: Console) -> Progress:
    """The display of a training run: minutes of ``train.max_minutes`` when it is set (the
    steps are then usually a bound never reached), else steps of ``train.steps``; both count
    from where a resumed run stands."""
    tc = trainer.cfg.train
    if tc.max_minutes:
        return Progress("train", 60.0 * tc.max_minutes, "min", console, start=trainer.spent_seconds)
    return Progress("train", tc.steps, "steps", console, start=trainer.step)


def live_viewer(port: int, console: Console):
    """The `LiveViewer` of ``--viewer PORT`` (checked before training starts)."""
    from ..viewer import require_viser
    from ..viewer.live import LiveViewer

    if distributed.launched():
        raise UserError("--viewer: not under torchrun (view the run with autoint view)")
    require_viser()
    return LiveViewer("127.0.0.1", port, console)


def data_overrides(path: str | None) -> list[str]:
    """The ``--set`` items ``--data PATH`` stands for (before the user's own, which win)."""
    if path is None:
        return []
    return [f"data.path={path}", f"name={Path(path).name or Path(path).resolve().name}"]


def train_with_progress(
    run_: Run, console: Console, config=None, overrides=(), restart: bool = False, also_start=None
) -> Trainer:
    """`Run.train` with the one progress display (`autoint_cli.progress`): steps done of
    ``train.steps``, or with a time budget (``train.max_minutes``) the minutes spent of it, on
    the budget's clock, with the time left at the rate it is being spent. Off a terminal, a
    plain line per logged step. ``also_start(trainer, resuming)`` runs before the first step
    too."""
    bar, training = None, None

    def on_start(trainer: Trainer, resuming: bool) -> None:
        nonlocal bar, training
        training = trainer
        cfg, scene = trainer.cfg, trainer.source.scene
        steps = cfg.train.steps
        console.print(
            f"[bold]{'resuming' if resuming else 'training'}[/] {trainer.run_dir} at step "
            f"{trainer.step}/{steps} on {trainer.device}: {scene.format} scene "
            f"{scene.source} ({len(scene.splits['train'])} training views, "
            f"{scene.width}×{scene.height}), {model_spec(cfg.model).describe(cfg)}"
            + (f", {distributed.world_size()} processes" if distributed.active() else "")
        )
        bar = training_progress(trainer, console)
        if also_start is not None:
            also_start(trainer, resuming)

    def on_log(log) -> None:
        info = (
            f"loss {log.loss:.4f}  PSNR {log.psnr:.2f}  "
            f"{log.rays_per_second / 1e3:.1f}k rays/s  lr {log.lr:.1e}"
        )
        if bar.minutes:  # the budget's minutes are the bar; the step goes to the status
            bar.update(training.spent_seconds, f"step {log.step}  {info}", line=True)
        else:
            bar.update(log.step, info, line=True)

    def on_val(rec) -> None:
        bar.print(
            f"step {rec['step']}: validation PSNR (integral renderer) "
            f"{rec['val_psnr']:.2f} dB on {rec['val_views']} view(s)"
        )

    def stop_bar() -> None:
        if bar is not None:
            bar.close(final=False)

    try:
        trainer = run_.train(config, overrides, restart, on_start, on_log, on_val)
    except Interrupted as stop:
        stop_bar()
        if stop.step is None:  # while the run was being set up: nothing of it was kept
            console.print(
                f"{stop}: stopped before training started; {run_.folder or 'the run'} is as it was"
            )
        elif distributed.is_main():  # every rank stopped at the same step; rank 0 saved it
            console.print(
                f"{stop}: saved checkpoint at step {stop.step} in {run_.folder}; run the same "
                "command to resume"
            )
        raise
    finally:
        stop_bar()
    if not distributed.is_main():  # ranks > 0 train silently; rank 0 reports
        return trainer
    cfg = trainer.cfg
    if trainer.step < cfg.train.steps and trainer.out_of_time():
        console.print(
            f"stopped {trainer.run_dir} at step {trainer.step}: train.max_minutes="
            f"{cfg.train.max_minutes:g} spent ({trainer.spent_seconds:.0f} s, "
            f"{cfg.train.clock} clock)"
        )
    else:
        console.print(f"trained {trainer.run_dir} to step {trainer.step}")
    return trainer
