"""The runs layer: one object per run folder that trains, renders and evaluates it.

Every CLI command, the scripts and the tests go through it::

    run = open_run("runs/lego")
    run.train()                       # or run.train("blender/lego", ["train.steps=500"])
    run.render("test", sections=16)   # → runs/lego/renders/test-N16
    run.evaluate("test", [8, 16, 32])

It owns what used to be spread over the commands: the device, CPU threads and allocator
policy of training, which (N, sampler) settings to evaluate, the names of render folders (one
place: `Run.render_folder`) and when an earlier render may be reused.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from . import distributed
from .config import load_config
from .device import keep_freed_memory, pick_device
from .errors import UserError
from .evaluation import SceneMetrics, SpeedPoint, ViewMetrics, aggregate
from .evaluation.evaluate import score_view, speed_point
from .evaluation.outputs import save_view_images
from .evaluation.views import (
    RenderRequest,
    RenderResult,
    has_float_colours,
    render_split,
    rendered,
    view_name,
    view_truth,
)
from .metrics import ScoringTools
from .progress import Progress
from .rays import SceneRaySource
from .render.model import RenderOptions, flops_per_ray
from .render.registry import ModelSpec, model_spec
from .training.checkpoint import load_checkpoint
from .training.config import RunConfig
from .training.logs import TrainLog, check_logger
from .training.run import CONFIG_NAME, load_run, note, scene_source, training_run
from .training.run import _requested as requested_config  # the config `training_run` resolves
from .training.trainer import StepLog, Trainer, build_model

SPEED_SECTIONS = (2, 4, 8, 16, 32, 64)  # the N swept by ``evaluate(speed=True)`` (Figure 6)
NO_LPIPS = ScoringTools()  # scoring without the LPIPS network (its value None)


def run_key(cfg: RunConfig) -> tuple[str, int | None, str]:
    """(model, N or None, scene): runs sharing a key would share a table row."""
    path = cfg.data.path
    scene = "builtin" if path.startswith("builtin") else Path(path).name
    return cfg.model, model_spec(cfg.model).n_sections(cfg), scene


def variants(folders: list[str]) -> list[str]:
    """A name per run folder: "" when its (model, N, scene) is unique among ``folders``, else
    the folder's name, so that e.g. two AutoInt N=32 runs on lego get a row each instead of
    being averaged into one. Folders that are not runs get "" (`open_run` says what is wrong)."""
    keys = []
    for folder in folders:
        config = Path(folder) / CONFIG_NAME
        keys.append(run_key(load_config(RunConfig, config)) if config.is_file() else None)
    return [
        Path(f).resolve().name if k is not None and keys.count(k) > 1 else ""
        for f, k in zip(folders, keys, strict=True)
    ]


@dataclass
class Evaluation:
    """One evaluated setting of a run: its render, per-view metrics and speed point."""

    n_sections: int | None  # None: a model without sections
    sampler: bool
    result: RenderResult
    views: list[ViewMetrics]
    speed: SpeedPoint
    as_trained: bool  # the run's own N and sampler (what its table row reports)
    notes: dict[str, str] = field(default_factory=dict)  # why a metric is missing, by name

    @property
    def scene(self) -> SceneMetrics:
        """The views combined by each registered metric's ``aggregate`` (one scene)."""
        return aggregate(self.views, self.notes)[0]

    @property
    def stats(self) -> dict:
        """The render's ``stats.json``: evaluations per ray, ms/frame, …"""
        return self.result.stats


class Run:
    """A run folder. Opening reads nothing; the config, checkpoint, model and scene load on
    first use (so a folder about to be trained needs nothing yet)."""

    def __init__(self, folder: str | Path | None, device=None, variant: str = ""):
        self.folder = None if folder is None else Path(folder)
        self.variant = variant  # told apart from other runs of the same method, N and scene
        self._device, self._loaded, self._model, self._source = device, None, None, None

    # -- what the folder holds ----------------------------------------------------------------
    def _load(self):
        if self._loaded is None:
            if self.folder is None:
                raise ValueError("Run: no folder (train it first)")
            self._loaded = load_run(str(self.folder))
        return self._loaded

    def at_checkpoint(self, path: str | Path) -> Run:
        """This run with the weights of the checkpoint or snapshot at ``path`` instead of the
        latest (e.g. a `train.snapshots` snapshot, for a time-to-quality curve)."""
        cfg, *rest = self._load()
        self._loaded = (cfg, load_checkpoint(path), *rest[1:])
        self._model = None
        return self

    @property
    def cfg(self):
        return self._load()[0]

    @property
    def state(self) -> dict:
        """The latest checkpoint (weights, history, timings)."""
        return self._load()[1]

    @property
    def step(self) -> int:
        return self.state["step"]

    @property
    def spec(self) -> ModelSpec:
        return model_spec(self.cfg.model)

    @property
    def device(self) -> torch.device:
        return pick_device(self._device or self.cfg.device)

    @property
    def sections(self) -> int | None:
        """N as trained (None: the model has no sections)."""
        return self.spec.n_sections(self.cfg)

    @property
    def method(self) -> str:
        return f"{self.spec.label} [{self.variant}]" if self.variant else self.spec.label

    @property
    def scene_name(self) -> str:
        return run_key(self.cfg)[2]

    @property
    def model(self) -> torch.nn.Module:
        """The latest checkpoint's model on `device`, in eval mode."""
        if self._model is None:
            if self.device.type == "cpu":
                keep_freed_memory()  # rendering reuses its large buffers too (measured 1.35×)
            model = build_model(self.cfg).to(self.device)
            model.load_state_dict(self.state["model"])
            self._model = model.eval()
        return self._model

    @property
    def source(self) -> SceneRaySource:
        if self._source is None:
            self._source = scene_source(self.cfg, training=False)
        return self._source

    def options(self, sections: int | None = None, sampler: bool = True) -> RenderOptions:
        """Render options from the run's config at ``sections`` (None: as trained)."""
        return self.spec.options(self.cfg, sections, sampler)

    # -- train --------------------------------------------------------------------------------
    def train(
        self,
        config: str | None = None,
        overrides: list[str] = (),
        restart: bool = False,
        on_start: Callable[[Trainer, bool], None] | None = None,
        on_log: Callable[[StepLog], None] | None = None,
        on_val: Callable[[dict], None] | None = None,
    ) -> Trainer:
        """Train (or resume) the folder under `training_run`'s lock and rules, logging to
        ``log.csv`` and ``loss.png`` (+ TensorBoard or W&B, ``train.logger``); ``config``
        None: the saved config (else the built-in defaults). ``on_start(trainer, resuming)``
        runs before the first step.
        A folder of None becomes ``runs/<name>``. SIGINT/SIGTERM: `Interrupted` after a
        checkpoint."""
        if not distributed.is_main():  # under torchrun: rank 0 alone opens (locks) the folder
            opened = distributed.broadcast(None)
            if opened is None:
                raise UserError("rank 0 could not open the run folder (its error says why)")
            cfg, self.folder, _ = opened
            trainer = self._trainer(cfg)
            trainer.fit()  # silent: rank 0 logs, validates into the log and saves
            return trainer
        opened = None
        try:
            # before the folder is touched: a logger asked for but not installed, a bad
            # device, a bad dataset (`training_run` checks the rest before writing)
            wanted = requested_config(config, list(overrides), self.folder)
            check_logger(wanted.train.logger)
            pick_device(wanted.device)
            source = scene_source(wanted)
            with training_run(config, list(overrides), self.folder, restart) as opened:
                distributed.broadcast(opened)
                cfg, folder, res = opened
                self.folder = folder
                trainer = self._trainer(cfg, source)
                for text in trainer.notes:
                    note(text)
                train_log = TrainLog(folder, trainer.step, cfg.train.logger, cfg)

                def logged(log: StepLog) -> None:
                    train_log.step(log, trainer.train_seconds)
                    if on_log:
                        on_log(log)

                def validated(record: dict) -> None:
                    train_log.validation(record, trainer.val_images)
                    if on_val:
                        on_val(record)

                if on_start:
                    on_start(trainer, res)
                try:
                    trainer.fit(logged, validated)
                finally:
                    train_log.close()
        finally:
            if opened is None:
                distributed.broadcast(None)  # the other ranks stop instead of waiting
        source = trainer.source
        self._loaded, self._model, self._source = None, None, source  # reload the new weights
        return trainer

    def _trainer(self, cfg: RunConfig, source: SceneRaySource | None = None) -> Trainer:
        """A `Trainer` for ``cfg`` in this folder, on its device with its thread/memory policy."""
        device = pick_device(cfg.device)
        if cfg.train.threads:
            torch.set_num_threads(cfg.train.threads)
        if device.type == "cpu":
            keep_freed_memory()  # reuse activation buffers instead of page-faulting them
        return Trainer(cfg, self.folder, source or scene_source(cfg), device)

    # -- render -------------------------------------------------------------------------------
    def render_folder(self, split: str, sections: int | None = None, sampler: bool = True) -> Path:
        """Where renders of ``split`` go (the one place they are named): ``renders/<split>``
        for the run as trained, ``<split>-N<k>`` for another N (uniform posts), and
        ``<split>-N<k>-uniform`` for the trained N with the sampler turned off."""
        trained = self.sections
        base = self.folder / "renders"
        if trained is None or sections in (None, trained):
            if sampler or not self.spec.has_sampler(self.cfg):
                return base / split
            return base / f"{split}-N{trained}-uniform"
        if self.spec.sampler_serves_any_n(self.cfg):  # the sampler's posts at this N, or not
            return base / (f"{split}-N{sections}" + ("" if sampler else "-uniform"))
        return base / f"{split}-N{sections}"

    def render(
        self,
        split: str = "test",
        sections: int | None = None,
        sampler: bool = True,
        every: int = 1,
        limit: int | None = None,
        out: str | Path | None = None,
        reuse: bool = False,
        write: bool = True,
        save_float: bool = True,
        on_view: Callable[[int, np.ndarray], None] | None = None,
        progress: Progress | None = None,
    ) -> RenderResult:
        """Render every ``every``-th view of ``split`` at ``sections`` (None: as trained) into
        `render_folder` (or ``out``); ``save_float``: with the float colours (``rgb_XXX.npy``,
        what a later evaluation can reuse). ``reuse``: take an earlier render of the same
        checkpoint and views from its folder instead, only where it saved its float colours
        (so the metrics are exactly those of a fresh render). ``on_view``, ``progress``: as
        `render_split` (not called for a reused render)."""
        folder = Path(out) if out else self.render_folder(split, sections, sampler)
        if reuse and out is None and (old := self.reusable(split, sections, sampler, every, limit)):
            return old
        request = RenderRequest.for_run(
            self.cfg, split, every=every, limit=limit, options=self.options(sections, sampler),
            write=write, save_float=save_float, step=self.step,
        )  # fmt: skip
        model, source = self.model, self.source
        return render_split(model, source, request, folder, self.device, on_view, progress)

    def reusable(
        self, split: str, sections=None, sampler: bool = True, every: int = 1, limit=None
    ) -> RenderResult | None:
        """The earlier render in `render_folder` of this checkpoint and these views, with its
        float colours; None where there is none."""
        folder = self.render_folder(split, sections, sampler)
        stats_file = folder / "stats.json"
        if split == "path" or not stats_file.is_file():
            return None
        stats = json.loads(stats_file.read_text())
        views = list(range(0, self.source.num_views(split), every))[: limit or None]
        same = (stats.get("step"), stats.get("every"), stats.get("views")) == (
            self.step,
            every,
            len(views),
        )
        # renders from before "float_colours" was recorded always wrote them
        floats = stats.get("float_colours", True) and has_float_colours(folder, views)
        if not same or not floats:
            return None  # another checkpoint or views, or a render without float colours
        return rendered(self.source, folder, split, views, stats)

    # -- evaluate -----------------------------------------------------------------------------
    def settings(
        self, sections: list[int] | None = None, speed: bool = False
    ) -> list[tuple[int | None, bool]]:
        """The (N, sampler) settings to evaluate: ``sections`` (default: the trained N, with
        ``speed`` `SPEED_SECTIONS`); the sampler at the trained N only, and with ``speed`` the
        trained N with uniform posts too. A model without sections: one setting (None)."""
        trained = self.sections
        if trained is None:
            return [(None, False)]
        sections = list(sections or (SPEED_SECTIONS if speed else [trained]))
        if not self.spec.has_sampler(self.cfg):
            return [(n, False) for n in sections]
        if self.spec.sampler_serves_any_n(self.cfg):  # the quantile sampler: every N
            return [(n, True) for n in sections] + [(n, False) for n in sections if speed]
        settings = [(n, True) for n in sections if n == trained]
        return settings + [(n, False) for n in sections if n != trained or speed]

    def evaluate(
        self,
        split: str = "test",
        sections: list[int] | None = None,
        speed: bool = False,
        every: int = 1,
        tools: ScoringTools = NO_LPIPS,
        reuse: bool = True,
        save_float: bool = False,
        images: Path | None = None,
        progress: Progress | None = None,
        only: list[tuple[int | None, bool]] | None = None,
    ) -> list[Evaluation]:
        """The one evaluation path: render (or reuse, `render`) and score every one of
        `settings` (or the (N, sampler) settings ``only``), one view at a time as it is
        rendered, with every registered metric (`autoint_cli.metrics`; ``tools``: the LPIPS
        network), and the render's evaluations per ray and ms/frame. ``save_float``: keep
        the float colours in the render folder (a later evaluation reuses them); ``images``:
        write each view's ground truth, prediction, error heat map and strip
        (`outputs.save_view_images`) into ``images/<render folder name>/``; ``progress``
        advances by one per view scored.

        Example: ``run.evaluate("test", every=8)[0].scene.psnr`` (the mean test PSNR)."""
        trained, has_sampler = self.sections, self.spec.has_sampler(self.cfg)
        label = self.method + ("" if trained is None else f" (trained N={trained})")
        out = []
        for n, sampler in self.settings(sections, speed) if only is None else only:
            folder = (
                None
                if images is None
                else Path(images) / self.render_folder(split, n, sampler).name
            )
            scored: list[ViewMetrics] = []

            def score(view: int, pred: np.ndarray, gt=None, n=n, folder=folder, scored=scored):
                gt = view_truth(self.source, split, view) if gt is None else gt
                name = view_name(self.source, split, view)
                scored.append(score_view(self.scene_name, self.method, n, name, pred, gt, tools))
                if folder is not None:
                    save_view_images(folder, name, pred, gt)
                if progress is not None:
                    progress.advance(info=f"{name}: {scored[-1].psnr:.2f} dB")

            old = self.reusable(split, n, sampler, every) if reuse else None
            if old is None:
                res = self.render(split, n, sampler, every, save_float=save_float, on_view=score)
                if distributed.active():  # each rank scored its views; rank order = view order
                    parts = distributed.gather(scored)
                    scored[:] = [] if parts is None else [v for part in parts for v in part]
            elif distributed.is_main():
                res = old
                for view, pred, gt in zip(old.views, old.rgb, old.gt, strict=True):
                    score(view, pred, gt)
            if not distributed.is_main():
                continue  # rank 0 holds every view's scores
            views = scored
            flops = flops_per_ray(self.model, self.options(n, sampler), res.stats["evals_per_ray"])
            mean_psnr = float(np.mean([v.psnr for v in views]))
            point = speed_point(label, n, None if n is None else sampler, flops, res, mean_psnr)
            as_trained = n is None or (n == trained and sampler == has_sampler)
            out.append(Evaluation(n, sampler, res, views, point, as_trained, tools.notes()))
        return out


def open_run(folder: str | Path | None, device=None, variant: str = "") -> Run:
    """The run in ``folder`` (None: ``runs/<name>`` once trained); ``device`` overrides the
    config's (a name or a ``torch.device``)."""
    return Run(folder, device, variant)
