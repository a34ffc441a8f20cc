"""`autoint compare`: AutoInt at several N against the NeRF baseline on any Blender or LLFF
scene, the same training budget each.

Vocabulary: a *method* is a name and its ``--set`` items — the `reproduce` table methods
(``autoint8`` … from `plan.autoint`, ``nerf`` from the model registry). A *row* is one
method's results on one scene (PSNR, SSIM, LPIPS, evaluations per ray, steps, ms/frame).

Three phases, each in processes of their own (`autoint_cli.jobs`, ``threads`` torch threads):

1. ``autoint train`` per method for ``minutes`` of ``clock`` (``cpu``: the process's own CPU
   time, so other users of a shared machine do not shrink one method's budget more than
   another's), ``parallel`` at a time; a run folder that spent its budget is reused.
2. ``autoint compare --worker RUN``: render every ``every``-th test view into
   ``RUN/renders/test`` (``autoint eval`` reuses them) → ``RUN/compare_row.json``.
3. ``autoint compare --timing RUN…``: one frame (test view 0) of every method in ``rounds``
   interleaved rounds (A B C D, B C D A, …) in one process: ms/frame is the median over rounds,
   the speed-up the median of NeRF's time over the method's in the same round, with min–max.

The config is the scene format's CPU preset (``blender/cpu``, ``llff/cpu``; the built-in scene:
``blender/builtin_cpu``); only ``data.path`` changes between scenes of one format.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..data import detect_format
from ..errors import UserError
from ..evaluation.evaluate import scoring_tools
from ..fileio import read_json, write_json, write_text
from ..jobs import Job, run_all, thread_env
from ..metrics import metrics
from ..render.model import render_rays
from ..render.registry import model_spec
from ..runs import open_run
from .plan import BUILTIN, autoint
from .samplers import POSTS_LABELS, SAMPLERS

# (method, target kind, bound): N=8 ≥ 15× faster per frame than NeRF, N=32 ≥ 4×, within 2 dB.
TARGETS = (("autoint8", "speed", 15.0), ("autoint32", "speed", 4.0), ("autoint32", "psnr", -2.0))
CPU_PRESETS = {"blender": "blender/cpu", "llff": "llff/cpu", BUILTIN: "blender/builtin_cpu"}


@dataclass
class Settings:
    """What `compare` runs: the flags of ``autoint compare`` (see its ``--help``)."""

    minutes: float = 30.0
    clock: str = "cpu"
    config: str | None = None  # None: the format's CPU preset (`CPU_PRESETS`)
    sections: tuple[int, ...] = (8, 16, 32)
    nerf: bool = True
    every: int = 8
    rounds: int = 3
    parallel: int = 4
    threads: int = 1
    lpips: str = "alex"
    overrides: list[str] = field(default_factory=list)
    eval_only: bool = False
    also: tuple[tuple[str, int], ...] = ()  # (sampler, N): extra AutoInt methods (`also_method`)


def scene_format(scene: str) -> str:
    """'blender' or 'llff' (the formats with a CPU preset) from the scene folder's files."""
    if scene == BUILTIN:
        return "blender"

    fmt = detect_format(Path(scene))
    if fmt not in ("blender", "llff"):
        raise UserError(f"{scene}: {fmt} scenes have no CPU preset (blender or llff)")
    return fmt


def methods(sections, nerf: bool, also=()) -> dict[str, tuple[str, ...]]:
    """Method name → ``--set`` items: AutoInt at each N (with the preset's sampler), AutoInt
    with each ``also`` (sampler, N), then NeRF."""
    out = dict(autoint(n) for n in sections)
    out.update(also_method(sampler, n) for sampler, n in also)
    return {**out, **(model_spec("nerf").methods() if nerf else {})}


def also_method(sampler: str, n: int) -> tuple[str, tuple[str, ...]]:
    """(name, ``--set`` items) of AutoInt at ``n`` sections with ``sampler`` (a key of
    `reproduce.samplers.SAMPLERS`), e.g. ``autoint8_grid``."""
    return f"autoint{n}_{sampler}", ("model=autoint", f"field.n_sections={n}", *SAMPLERS[sampler])


def also_label(method: str, sampler: str) -> str:
    """The table's name of an ``--also`` row: the method and its posts."""
    return f"{method} ({POSTS_LABELS.get(sampler, sampler + ' posts')})"


def parse_also(text: str) -> tuple[str, int]:
    """``SAMPLER@N`` (``--also``) → (sampler, N); a `UserError` naming the value otherwise."""
    sampler, _, n = text.partition("@")
    if sampler not in SAMPLERS or not n.isdigit() or int(n) < 1:
        raise UserError(
            f"--also {text}: expected SAMPLER@N with SAMPLER one of {', '.join(SAMPLERS)} and "
            "N ≥ 1, e.g. grid@8"
        )
    return sampler, int(n)


def overrides(scene: str, s: Settings, extra) -> list[str]:
    """The ``--set`` items of one method's training: only ``data.path`` depends on the scene."""
    budget = [f"train.max_minutes={s.minutes}", f"train.clock={s.clock}"]
    return [f"data.path={scene}", *extra, *s.overrides, *budget, f"train.threads={s.threads}"] + [
        "device=cpu"
    ]


def _run_all(jobs: list[Job], parallel: int) -> None:
    run_all(jobs, parallel, on_finish=lambda f: print(
        f"{f.job.name}: finished (exit {f.returncode})", flush=True))  # fmt: skip


def _autoint(*args: str) -> list[str]:
    return [sys.executable, "-m", "autoint_cli", *args]


def evaluate(run_dir: Path, every: int, threads: int, lpips: str) -> dict:
    """Render the test split of one trained run → its row of the table (no timing): the
    scene's value of every registered metric (`Run.evaluate`, the one evaluation path)."""
    import torch

    if threads:
        torch.set_num_threads(threads)
    device = torch.device("cpu")
    run = open_run(run_dir, device)
    tools = scoring_tools(lpips, device)
    with torch.no_grad():
        (e,) = run.evaluate("test", every=every, tools=tools, save_float=True)  # as trained
    state, stats = run.state, e.stats
    return {
        "method": run.spec.label,
        "N": run.sections,
        **e.scene.values,
        "lpips_protocol": tools.lpips_text,
        "evals_per_ray": stats["evals_per_ray"],
        "evals_per_ray_actual": stats["evals_per_ray_actual"],
        "train_minutes": float(state.get("train_seconds", 0.0)) / 60.0,
        "train_cpu_minutes": float(state.get("train_cpu_seconds", 0.0)) / 60.0,
        "steps": run.step,
        "views": stats["views"],
        "size": f"{stats['width']}x{stats['height']}",
    }


def time_frames(run_dirs: list[Path], rounds: int, threads: int) -> dict[str, list[float]]:
    """Wall-clock ms of one frame (test view 0) per method and round, interleaved: round r
    renders the methods starting from the r-th, so none always runs first or last."""
    import torch

    if threads:
        torch.set_num_threads(threads)
    runs = [open_run(d, torch.device("cpu")) for d in run_dirs]
    rays = [r.source.view("test", 0)[0] for r in runs]
    bgs = [r.source.background for r in runs]

    def frame(i: int, n_rays: int | None = None) -> float:
        run = runs[i]
        t0 = time.perf_counter()
        render_rays(run.model, rays[i][:n_rays], bgs[i], run.cfg.render.chunk, run.options())
        return 1e3 * (time.perf_counter() - t0)

    for i, run in enumerate(runs):  # warm-up: one chunk each
        frame(i, run.cfg.render.chunk)
    ms: dict[str, list[float]] = {d.name: [] for d in run_dirs}
    for r in range(rounds):
        for k in range(len(runs)):
            i = (r + k) % len(runs)
            ms[run_dirs[i].name].append(frame(i))
    return ms


def add_timing(rows: dict[str, dict], ms: dict[str, list[float]]) -> None:
    """ms/frame (median) and the speed-up over NeRF (median and min–max of per-round ratios)."""
    nerf = ms.get("nerf")
    for name, row in rows.items():
        row["ms_per_frame"] = statistics.median(ms[name])
        row["ms_per_frame_rounds"] = [round(t, 1) for t in ms[name]]
        if nerf:
            ratios = [a / b for a, b in zip(nerf, ms[name], strict=True)]
            row["speedup"] = statistics.median(ratios)
            row["speedup_range"] = [min(ratios), max(ratios)]


def table(rows: dict[str, dict]) -> list[str]:
    """The rows as a Markdown table, with the speed-up and PSNR gap against NeRF."""
    nerf = rows.get("nerf")
    shown = metrics()
    head = "| method | N | " + "".join(f"{m.header} | " for m in shown)
    head += "ms/frame | evals/ray nominal | evals/ray actual | steps | train CPU / wall min | "
    head += "speed-up vs NeRF [min–max] | ΔPSNR vs NeRF |"
    lines = [head, "|" + "---|" * (9 + len(shown))]
    for r in rows.values():
        speed = "–"
        if "speedup" in r:
            lo, hi = r["speedup_range"]
            speed = f"{r['speedup']:.1f}× [{lo:.1f}–{hi:.1f}]"
        gap = f"{r['psnr'] - nerf['psnr']:+.2f}" if nerf else "–"
        values = "".join(
            "– | " if r.get(m.name) is None else f"{r[m.name]:.{m.digits}f} | " for m in shown
        )
        lines.append(
            f"| {r['method']} | {r['N'] or '–'} | {values}{r['ms_per_frame']:.1f} "
            f"| {r['evals_per_ray']} | {r['evals_per_ray_actual']:.1f} "
            f"| {r['steps']} | {r['train_cpu_minutes']:.1f} / {r['train_minutes']:.1f} "
            f"| {speed} | {gap} |"
        )
    return lines


def targets(rows: dict[str, dict]) -> list[str]:
    """PASS/MISS per `TARGETS` entry whose method was run (none without NeRF)."""
    nerf, out = rows.get("nerf"), []
    if nerf is None:
        return out
    for name, kind, bound in TARGETS:
        if name not in rows:
            continue
        r = rows[name]
        if kind == "speed":
            v = r["speedup"]
            ok, what = v >= bound, f"{name} renders {v:.1f}× faster than NeRF (target ≥ {bound:g}×)"
        else:
            v = r["psnr"] - nerf["psnr"]
            ok, what = v >= bound, f"{name} PSNR {v:+.2f} dB vs NeRF (target ≥ {bound:+g} dB)"
        out.append(f"{'PASS' if ok else 'MISS'}: {what}")
    return out


def scene_name(scene: str) -> str:
    return BUILTIN if scene == BUILTIN else Path(scene).resolve().name


def compare(scene: str, out: Path, s: Settings) -> str:
    """All three phases on one scene; writes ``out/results.json`` and ``out/table.md`` and
    returns the table's text."""
    fmt = scene_format(scene)
    config = s.config or CPU_PRESETS[BUILTIN if scene == BUILTIN else fmt]
    out.mkdir(parents=True, exist_ok=True)
    todo = methods(s.sections, s.nerf, s.also)
    if not s.eval_only:
        jobs = []
        for name, extra in todo.items():
            cmd = _autoint("train", config, "--run-dir", str(out / name))
            cmd += [a for item in overrides(scene, s, extra) for a in ("--set", item)]
            jobs.append(Job(name, cmd, out / f"{name}.log", s.threads))
            print(f"training {name} ({s.minutes:g} {s.clock} min) → {out / name}", flush=True)
        _run_all(jobs, s.parallel)
    print(f"rendering the test views (every {s.every}), {s.parallel} at a time", flush=True)
    flags = ["--every", str(s.every), "--threads", str(s.threads), "--lpips", s.lpips]
    worker = {m: _autoint("compare", "--worker", str(out / m), *flags) for m in todo}
    _run_all([Job(m, c, out / f"{m}.eval.log", s.threads) for m, c in worker.items()], s.parallel)
    rows = {m: read_json(out / m / "compare_row.json") for m in todo}
    for sampler, n in s.also:  # the table tells the extra AutoInt rows apart by their posts
        row = rows[also_method(sampler, n)[0]]
        row["method"] = also_label(row["method"], sampler)
    print(f"timing one frame per method, {s.rounds} interleaved rounds", flush=True)
    load = os.getloadavg()[0]
    cmd = _autoint("compare", "--timing", *(str(out / m) for m in todo))
    cmd += ["--rounds", str(s.rounds), "--threads", str(s.threads)]
    done = subprocess.run(cmd, capture_output=True, text=True, env=thread_env(s.threads))
    if done.returncode:
        raise UserError(f"{out}: timing failed: {done.stderr.strip().splitlines()[-1:]}")
    add_timing(rows, read_json_line(done.stdout))
    load = max(load, os.getloadavg()[0])
    first = next(iter(rows.values()))
    sets = f" + {' '.join(s.overrides)}" if s.overrides else ""
    setting = (
        f"{scene_name(scene)} ({fmt}, {first['size']}, {config}{sets}), {s.minutes:g} {s.clock} "
        f"min of training per method, --parallel {s.parallel} --threads {s.threads}; test views "
        f"every {s.every} ({first['views']} views), {first['lpips_protocol']}; ms/frame: median "
        f"of {s.rounds} interleaved rounds on {s.threads} thread(s), load average up to {load:.1f}"
    )
    text = "\n".join([f"Comparison: {setting}", "", *table(rows), "", *targets(rows)])
    write_text(out / "table.md", text + "\n")
    write_json(out / "results.json", rows)
    return text


def read_json_line(stdout: str) -> dict:
    """The JSON object on the last line of a worker's output."""
    import json

    return json.loads(stdout.strip().splitlines()[-1])
