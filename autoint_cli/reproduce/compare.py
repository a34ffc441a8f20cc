"""`autoint compare`: AutoInt at several N against the NeRF baseline on any Blender or LLFF
scene, the same training budget each.

Vocabulary: a *method* is a name and its ``--set`` items — the `reproduce` table methods
(``autoint8`` … from `plan.autoint`, ``nerf`` from the model registry, ``nerf-occ``: NeRF with
the occupancy-grid sampler). A *row* is one
method's results on one scene (PSNR, SSIM, LPIPS, evaluations per ray, steps, ms/frame).

Three phases, each in processes of their own (`autoint_cli.jobs`, ``threads`` torch threads):

1. ``autoint train`` per method for ``minutes`` of ``clock`` (``cpu``: the process's own CPU
   time, so other users of a shared machine do not shrink one method's budget more than
   another's), ``parallel`` at a time; a run folder that spent its budget is reused.
2. ``autoint compare --worker RUN``: render every ``every``-th test view into
   ``RUN/renders/test`` (``autoint eval`` reuses them) → ``RUN/compare_row.json``; a row of
   the run's latest checkpoint, scored with the same views, LPIPS and device, is reused.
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
from ..device import synchronize
from ..errors import UserError
from ..evaluation.evaluate import scoring_tools
from ..evaluation.quality_curves import plot_curves, time_to_quality_lines
from ..evaluation.records import row_label
from ..evaluation.speed import SpeedPoint, pareto_front, plot_speed
from ..fileio import read_json, write_json, write_text
from ..jobs import Job, run_all, thread_env
from ..metrics import metrics, psnr
from ..render.model import render_rays
from ..render.registry import model_spec
from ..runs import open_run
from ..training.checkpoint import latest_checkpoint, list_snapshots
from .plan import BUILTIN, autoint
from .samplers import POSTS_LABELS, SAMPLERS

# (method, target kind, bound): N=8 ≥ 15× faster per frame than NeRF, N=32 ≥ 4×, within 2 dB.
TARGETS = (("autoint8", "speed", 15.0), ("autoint32", "speed", 4.0), ("autoint32", "psnr", -2.0))
CPU_PRESETS = {"blender": "blender/cpu", "llff": "llff/cpu", BUILTIN: "blender/builtin_cpu"}
NERF_OCC = "nerf-occ"  # NeRF with the occupancy-grid sampler: the peer a user would pick today
NERF_ROWS = {"nerf": "NeRF", NERF_OCC: "NeRF+occ"}  # the rows speed-ups are against
CURVE_VIEWS = 3  # test views of the subset each snapshot is scored on (time to quality)
SNAPSHOTS = 10  # snapshots per run: every tenth of the budget
VIEWS_WANTED = 8  # the default view subset: at least this many test views where there are


@dataclass
class Settings:
    """What `compare` runs: the flags of ``autoint compare`` (see its ``--help``)."""

    minutes: float = 30.0
    clock: str = "cpu"
    config: str | None = None  # None: the format's CPU preset (`CPU_PRESETS`)
    sections: tuple[int, ...] = (8, 16, 32)
    baselines: tuple[str, ...] = tuple(NERF_ROWS)  # the NeRF rows (`NERF_ROWS` keys) to train
    every: int = 0  # 0: every k-th test view with k giving at least VIEWS_WANTED views
    rounds: int = 3
    parallel: int = 4
    threads: int = 1
    lpips: str = "alex"
    overrides: list[str] = field(default_factory=list)
    eval_only: bool = False
    also: tuple[tuple[str, int], ...] = ()  # (sampler, N): extra AutoInt methods (`also_method`)
    samplers: tuple[str, ...] = ()  # AutoInt at each N with each of these (none: the preset's)
    device: str = "cpu"  # where every method trains, renders and is timed


def scene_format(scene: str) -> str:
    """'blender' or 'llff' (the formats with a CPU preset) from the scene folder's files."""
    if scene == BUILTIN:
        return "blender"

    fmt = detect_format(Path(scene))
    if fmt not in ("blender", "llff"):
        raise UserError(f"{scene}: {fmt} scenes have no CPU preset (blender or llff)")
    return fmt


def methods(
    sections, baselines=tuple(NERF_ROWS), also=(), samplers=()
) -> dict[str, tuple[str, ...]]:
    """Method name → ``--set`` items: AutoInt at each N (with the preset's sampler, or with
    each of ``samplers``), AutoInt with each ``also`` (sampler, N), then the ``baselines``
    (`NERF_ROWS` keys: vanilla NeRF, NeRF with the occupancy grid)."""
    out = {}
    for n in sections:
        if samplers:
            out.update(also_method(sampler, n) for sampler in samplers)
        else:
            out.update([autoint(n)])
    out.update(also_method(sampler, n) for sampler, n in also)
    if "nerf" in baselines:
        out.update(model_spec("nerf").methods())
    if NERF_OCC in baselines:
        out[NERF_OCC] = ("model=nerf", "nerf.sampler.kind=occupancy")
    return out


def method_label(name: str, row_method: str) -> str:
    """The table's name of a method: AutoInt rows with their posts, NeRF with its sampling."""
    if name == NERF_OCC:
        return "NeRF + occupancy grid"
    if name == "nerf":
        return "NeRF (coarse + fine)"
    sampler = name.partition("_")[2]
    return also_label(row_method, sampler) if sampler else row_method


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
    budget.append(f"train.snapshots={SNAPSHOTS}")  # time to quality: not charged to the budget
    return [f"data.path={scene}", *extra, *s.overrides, *budget, f"train.threads={s.threads}"] + [
        f"device={s.device}"
    ]


def views_every(n_views: int, wanted: int = VIEWS_WANTED) -> int:
    """The stride k of the default view subset: every k-th of ``n_views`` test views gives at
    least ``wanted`` views where the split has that many (else all of them).

    Example::

        >>> views_every(200), views_every(3)  # NeRF-synthetic's test split; LLFF's fern
        (25, 1)
    """
    return max(1, n_views // wanted)


def _run_all(jobs: list[Job], parallel: int) -> None:
    run_all(jobs, parallel, on_finish=lambda f: print(
        f"{f.job.name}: finished (exit {f.returncode})", flush=True))  # fmt: skip


def _autoint(*args: str) -> list[str]:
    return [sys.executable, "-m", "autoint_cli", *args]


def request(every: int, lpips: str, device) -> dict:
    """What a row's scores depend on besides the weights: the view subset asked for (0: the
    default), LPIPS, the device."""
    return {"every": every, "lpips": lpips, "device": str(device)}


def scored(run_dir: Path, wanted: dict) -> bool:
    """Whether ``run_dir/compare_row.json`` holds the scores of the run's latest checkpoint
    (by its step: a spent run resumed by `compare` saves the same step again) under ``wanted``
    (`request`): then `compare` reuses the row instead of rendering again."""
    path, ckpt = run_dir / "compare_row.json", latest_checkpoint(run_dir)
    if not path.is_file() or ckpt is None:
        return False
    row = read_json(path)
    return row.get("request") == wanted and row.get("checkpoint") == ckpt.name


def evaluate(run_dir: Path, every: int, threads: int, lpips: str, device: str = "cpu") -> dict:
    """Render the test split of one trained run → its row of the table (no timing): the
    scene's value of every registered metric (`Run.evaluate`, the one evaluation path), and
    its time-to-quality curve (`quality_curve`). ``every`` 0: `views_every`."""
    import torch

    if threads:
        torch.set_num_threads(threads)
    device, every_asked = torch.device(device), every
    run = open_run(run_dir, device)
    every = every or views_every(run.source.num_views("test"))
    tools = scoring_tools(lpips, device)
    with torch.no_grad():
        (e,) = run.evaluate("test", every=every, tools=tools, save_float=True)  # as trained
    state, stats = run.state, e.stats
    return {
        "request": request(every_asked, lpips, device),
        "checkpoint": latest_checkpoint(run_dir).name,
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
        "every": every,
        "size": f"{stats['width']}x{stats['height']}",
        "curve": quality_curve(run_dir, every, device),
    }


def quality_curve(run_dir: Path, every: int, device) -> list[list[float]]:
    """Test PSNR on the first `CURVE_VIEWS` views of the subset at each snapshot of the run
    (`train.snapshots`) and at its end: ``[[training seconds on its clock, PSNR], …]``."""
    import numpy as np
    import torch

    points, run = [], open_run(run_dir, device)  # one run: its config and scene load once
    for path in [*list_snapshots(run_dir), latest_checkpoint(run_dir)]:
        run.at_checkpoint(path)
        with torch.no_grad():
            res = run.render("test", every=every, limit=CURVE_VIEWS, write=False)
        score = float(np.mean([psnr(p, g) for p, g in zip(res.rgb, res.gt, strict=True)]))
        key = "train_cpu_seconds" if run.cfg.train.clock == "cpu" else "train_seconds"
        points.append([float(run.state.get(key, 0.0)), score])
    return points


def time_frames(
    run_dirs: list[Path], rounds: int, threads: int, device: str = "cpu"
) -> dict[str, list[float]]:
    """Wall-clock ms of one frame (test view 0) per method and round, interleaved: round r
    renders the methods starting from the r-th, so none always runs first or last (the device
    synchronised around each frame)."""
    import torch

    if threads:
        torch.set_num_threads(threads)
    dev = torch.device(device)
    runs = [open_run(d, dev) for d in run_dirs]
    rays = [r.source.view("test", 0)[0] for r in runs]
    bgs = [r.source.background for r in runs]

    def frame(i: int, n_rays: int | None = None) -> float:
        run = runs[i]
        r, bg = rays[i][:n_rays].to(dev), None if bgs[i] is None else bgs[i].to(dev)
        synchronize(dev)
        t0 = time.perf_counter()
        render_rays(run.model, r, bg, run.cfg.render.chunk, run.options())
        synchronize(dev)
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
    """ms/frame (median) and the speed-up over each NeRF row (`NERF_ROWS`: median and min–max
    of the per-round ratios)."""
    for name, row in rows.items():
        row["ms_per_frame"] = statistics.median(ms[name])
        row["ms_per_frame_rounds"] = [round(t, 1) for t in ms[name]]
        for ref in NERF_ROWS:
            if ref in ms:
                ratios = [a / b for a, b in zip(ms[ref], ms[name], strict=True)]
                row[f"speedup_{ref}"] = statistics.median(ratios)
                row[f"speedup_{ref}_range"] = [min(ratios), max(ratios)]


def front(rows: dict[str, dict]) -> list[str]:
    """The methods on the Pareto front of (ms/frame, PSNR), fastest first."""
    names = list(rows)
    points = [speed_point(r) for r in rows.values()]
    return [names[i] for i in pareto_front(points)]


def speed_point(row: dict) -> SpeedPoint:
    return SpeedPoint(
        row["method"], row["N"], None, row["psnr"], row["ms_per_frame"],
        row["evals_per_ray_actual"], 0.0,
    )  # fmt: skip


def table(rows: dict[str, dict]) -> list[str]:
    """The rows as a Markdown table: the metrics, the cost, the speed-up and PSNR gap against
    each NeRF row, and ★ on the Pareto front of speed against PSNR."""
    refs = {ref: label for ref, label in NERF_ROWS.items() if ref in rows}
    on_front = set(front(rows))
    shown = metrics()
    head = "| method | N | " + "".join(f"{m.header} | " for m in shown)
    head += "ms/frame | evals/ray nominal | evals/ray actual | steps | train CPU / wall min | "
    head += "".join(f"× vs {label} [min–max] | ΔPSNR vs {label} | " for label in refs.values())
    head += "front |"
    lines = [head, "|" + "---|" * (9 + len(shown) + 2 * len(refs))]
    for name, r in rows.items():
        versus = ""
        for ref in refs:
            lo, hi = r[f"speedup_{ref}_range"]
            versus += f"{r[f'speedup_{ref}']:.1f}× [{lo:.1f}–{hi:.1f}] "
            versus += f"| {r['psnr'] - rows[ref]['psnr']:+.2f} | "
        values = "".join(
            "– | " if r.get(m.name) is None else f"{r[m.name]:.{m.digits}f} | " for m in shown
        )
        lines.append(
            f"| {r['method']} | {r['N'] or '–'} | {values}{r['ms_per_frame']:.1f} "
            f"| {r['evals_per_ray']} | {r['evals_per_ray_actual']:.1f} "
            f"| {r['steps']} | {r['train_cpu_minutes']:.1f} / {r['train_minutes']:.1f} "
            f"| {versus}{'★' if name in on_front else ''} |"
        )
    return lines


def targets(rows: dict[str, dict]) -> list[str]:
    """PASS/MISS per `TARGETS` entry whose method was run against vanilla NeRF, and the
    frontier's: NeRF + occupancy grid at least vanilla NeRF's PSNR with at most a quarter of
    its actual evaluations (both rows needed); some AutoInt row at NeRF + occupancy grid's
    PSNR or better at least 3× faster (the occupancy row needed)."""
    nerf, occ, out = rows.get("nerf"), rows.get(NERF_OCC), []
    for name, kind, bound in TARGETS if nerf is not None else ():
        if name not in rows:
            continue
        r = rows[name]
        if kind == "speed":
            v = r["speedup_nerf"]
            ok, what = v >= bound, f"{name} renders {v:.1f}× faster than NeRF (target ≥ {bound:g}×)"
        else:
            v = r["psnr"] - nerf["psnr"]
            ok, what = v >= bound, f"{name} PSNR {v:+.2f} dB vs NeRF (target ≥ {bound:+g} dB)"
        out.append(f"{'PASS' if ok else 'MISS'}: {what}")
    if occ is None:
        return out
    if nerf is not None:
        share = occ["evals_per_ray_actual"] / max(nerf["evals_per_ray_actual"], 1e-9)
        ok = occ["psnr"] >= nerf["psnr"] and share <= 0.25
        out.append(
            f"{'PASS' if ok else 'MISS'}: NeRF + occupancy grid "
            f"{occ['psnr'] - nerf['psnr']:+.2f} dB vs NeRF with {share:.2f} of its actual "
            "evaluations per ray (target ≥ +0, ≤ 0.25)"
        )
    autoint = {m: r for m, r in rows.items() if m not in NERF_ROWS}
    good = {m: r for m, r in autoint.items() if r["psnr"] >= occ["psnr"]}
    if good:
        best = max(good, key=lambda m: good[m][f"speedup_{NERF_OCC}"])
        v = good[best][f"speedup_{NERF_OCC}"]
        what = f"{best} ({good[best]['psnr']:.2f} dB) renders {v:.1f}× faster than NeRF + "
        out.append(f"{'PASS' if v >= 3 else 'MISS'}: {what}occupancy grid (target ≥ 3×)")
    elif autoint:
        best = max(autoint, key=lambda m: autoint[m]["psnr"])
        gap = autoint[best]["psnr"] - occ["psnr"]
        out.append(
            f"MISS: no AutoInt row reaches NeRF + occupancy grid's {occ['psnr']:.2f} dB (best: "
            f"{best}, {gap:+.2f} dB, {autoint[best][f'speedup_{NERF_OCC}']:.1f}× its speed)"
        )
    return out


def curves(rows: dict[str, dict]) -> dict[str, list]:
    """Row label with its N (``AutoInt (uniform posts) N=8``) → its time-to-quality curve."""
    return {row_label(r["method"], r["N"]): r.get("curve") or [] for r in rows.values()}


def time_to_quality(rows: dict[str, dict]) -> list[str]:
    """Per method, the training time it needs to reach each other method's final PSNR."""
    return time_to_quality_lines(curves(rows))


def scene_name(scene: str) -> str:
    return BUILTIN if scene == BUILTIN else Path(scene).resolve().name


def compare(scene: str, out: Path, s: Settings) -> str:
    """All three phases on one scene; writes ``out/results.json`` and ``out/table.md`` and
    returns the table's text."""
    fmt = scene_format(scene)
    config = s.config or CPU_PRESETS[BUILTIN if scene == BUILTIN else fmt]
    out.mkdir(parents=True, exist_ok=True)
    todo = methods(s.sections, s.baselines, s.also, s.samplers)
    if not s.eval_only:
        jobs = []
        for name, extra in todo.items():
            cmd = _autoint("train", config, "--run-dir", str(out / name))
            cmd += [a for item in overrides(scene, s, extra) for a in ("--set", item)]
            jobs.append(Job(name, cmd, out / f"{name}.log", s.threads))
            print(f"training {name} ({s.minutes:g} {s.clock} min) → {out / name}", flush=True)
        _run_all(jobs, s.parallel)
    subset = f"every {s.every}" if s.every else f"at least {VIEWS_WANTED} where there are"
    print(f"rendering the test views ({subset}), {s.parallel} at a time", flush=True)
    flags = ["--every", str(s.every), "--threads", str(s.threads), "--lpips", s.lpips]
    flags += ["--device", s.device]
    wanted = request(s.every, s.lpips, s.device)
    todo_rows = [m for m in todo if not scored(out / m, wanted)]
    worker = {m: _autoint("compare", "--worker", str(out / m), *flags) for m in todo_rows}
    _run_all([Job(m, c, out / f"{m}.eval.log", s.threads) for m, c in worker.items()], s.parallel)
    rows = {m: read_json(out / m / "compare_row.json") for m in todo}
    for name, row in rows.items():  # the table tells the rows apart by posts and sampling
        row["method"] = method_label(name, row["method"])
    print(f"timing one frame per method, {s.rounds} interleaved rounds", flush=True)
    load = os.getloadavg()[0]
    cmd = _autoint("compare", "--timing", *(str(out / m) for m in todo))
    cmd += ["--rounds", str(s.rounds), "--threads", str(s.threads), "--device", s.device]
    done = subprocess.run(cmd, capture_output=True, text=True, env=thread_env(s.threads))
    if done.returncode:
        raise UserError(f"{out}: timing failed: {done.stderr.strip().splitlines()[-1:]}")
    add_timing(rows, read_json_line(done.stdout))
    load = max(load, os.getloadavg()[0])
    first = next(iter(rows.values()))
    sets = f" + {' '.join(s.overrides)}" if s.overrides else ""
    setting = (
        f"{scene_name(scene)} ({fmt}, {first['size']}, {config}{sets}), {s.minutes:g} {s.clock} "
        f"min of training per method on {s.device}, --parallel {s.parallel} --threads "
        f"{s.threads}; test views every {first['every']} ({first['views']} views), "
        f"{first['lpips_protocol']}; ms/frame: median of {s.rounds} interleaved rounds on "
        f"{s.threads} thread(s), load average up to {load:.1f}"
    )
    title = f"{scene_name(scene)}, {s.minutes:g} {s.clock} min per method"
    plot_speed([speed_point(r) for r in rows.values()], out / "frontier.png", title)
    plot_curves(curves(rows), out / "curves.png", title)
    quality = [
        f"Time to quality (training {s.clock} time to reach each final PSNR, first "
        f"{CURVE_VIEWS} views of the subset, snapshots every tenth of the budget):",
        "", *time_to_quality(rows),
    ]  # fmt: skip
    text = "\n".join([f"Comparison: {setting}", "", *table(rows), "", *targets(rows), "", *quality])
    write_text(out / "table.md", text + "\n")
    write_json(out / "results.json", rows)
    return text


def read_json_line(stdout: str) -> dict:
    """The JSON object on the last line of a worker's output."""
    import json

    return json.loads(stdout.strip().splitlines()[-1])
