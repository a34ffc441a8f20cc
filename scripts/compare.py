#!/usr/bin/env python
"""AutoInt N=8/16/32 against the NeRF baseline on any Blender or LLFF scene, equal budget each.

The scene's format picks the config (``configs/<format>/cpu.yaml``); only ``data.path`` changes
between scenes of one format. Three phases:

1. Train every method with `autoint train` for ``--minutes`` of ``train.clock`` (default
   ``cpu``: the process's own CPU time, so other users of a shared machine do not shrink one
   method's budget more than another's), ``--parallel`` processes of ``--threads`` threads at a
   time (parallel 4: all four at once, under the same contention). A run folder that already
   spent its budget is reused.
2. Render every ``--every``-th test view of each method (``--parallel`` at a time) into
   ``RUN/renders/test`` (``autoint eval`` reuses them) → PSNR, SSIM, LPIPS (AlexNet),
   evaluations per ray (nominal; actual: box misses and early termination).
3. Time one frame (the first test view) of every method in ``--rounds`` interleaved rounds
   (A B C D, B C D A, …) in one process: ms/frame is the median wall-clock over rounds, the
   speed-up the median over rounds of NeRF's time over the method's in the same round, with
   its min–max; the load average is recorded.

    python scripts/compare.py datasets/nerf_llff_data/fern --minutes 30 --parallel 4
    python scripts/compare.py builtin --minutes 0.1 --every 2   # plumbing smoke

Writes ``OUT/results.json`` and ``OUT/table.md`` (OUT: ``runs/compare_<scene>``) and prints the
table with the targets (N=8 ≥ 15× faster per frame than NeRF, N=32 ≥ 4×, N=32 within 2 dB).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the workers import autoint_cli from this checkout
from autoint_cli.jobs import Job, run_jobs, thread_env  # noqa: E402

# The built-in scene is small and Lambertian: tiny networks, no view input, box from the scene.
BUILTIN = [
    "data.aabb=scene",
    "data.factor=1",
    "field.width=64",
    "field.layers=4",
    "field.position_bands=6",
    "field.orientation_bands=0",
    "field.sampler_width=64",
    "field.sampler_layers=3",
    "nerf.width=64",
    "nerf.layers=4",
    "nerf.skip=2",
    "nerf.position_bands=6",
    "nerf.direction_bands=-1",
    "train.lr=3e-3",
]


def scene_format(scene: str) -> str:
    """'blender' or 'llff' (the formats with a CPU config) from the scene folder's files."""
    if scene == "builtin":
        return "blender"
    from autoint_cli.data import detect_format

    fmt = detect_format(Path(scene))
    if fmt not in ("blender", "llff"):
        raise SystemExit(f"{scene}: {fmt} scenes have no CPU config (blender or llff)")
    return fmt


def methods(sections: list[int], nerf: bool) -> dict[str, list[str]]:
    out = {f"autoint_N{n}": [f"field.n_sections={n}"] for n in sections}
    if nerf:
        out["nerf"] = ["model=nerf"]
    return out


def overrides(args, extra: list[str]) -> list[str]:
    data = (
        ["data.path=builtin", *BUILTIN] if args.scene == "builtin" else [f"data.path={args.scene}"]
    )
    return [
        *data,
        *extra,
        *args.overrides,
        f"train.max_minutes={args.minutes}",
        f"train.clock={args.clock}",
        f"train.threads={args.threads}",
        "device=cpu",
    ]


def run_parallel(jobs: list[Job], parallel: int) -> None:
    """Run the jobs, ``parallel`` at a time; exit naming failures."""
    done = run_jobs(jobs, parallel, on_finish=lambda f: print(
        f"{f.job.name}: finished (exit {f.returncode})", flush=True))  # fmt: skip
    failed = [f.job.name for f in done if f.returncode]
    if failed:
        sys.exit(f"failed: {', '.join(failed)} (see the logs in {jobs[0].log.parent})")


def train_all(args, todo: dict[str, list[str]]) -> None:
    """`autoint train` per method; logs in OUT/NAME.log."""
    jobs = []
    for name, extra in todo.items():
        cmd = [sys.executable, "-m", "autoint_cli.cli.main", "train", str(args.config)]
        for item in overrides(args, extra):
            cmd += ["--set", item]
        cmd += ["--run-dir", str(args.out / name)]
        jobs.append(Job(name, cmd, args.out / f"{name}.log", args.threads))
        print(f"training {name} ({args.minutes:g} {args.clock} min) → {args.out / name}")
    run_parallel(jobs, args.parallel)


def evaluate(run_dir: Path, every: int, threads: int, lpips: str) -> dict:
    """Render the test split of one trained run → one row of the table (no timing)."""
    import numpy as np
    import torch

    from autoint_cli.evaluation.evaluate import make_lpips, view_metrics
    from autoint_cli.runs import open_run

    if threads:
        torch.set_num_threads(threads)
    device = torch.device("cpu")
    run = open_run(run_dir, device)
    n = run.sections
    with torch.no_grad():
        res = run.render("test", every=every, reuse=True)
    lpips_model, lpips_text = make_lpips(lpips, device)
    views = view_metrics(run.scene_name, run.method, res, n, lpips_model)
    state = run.state
    return {
        "method": run.spec.label,
        "N": n,
        "psnr": float(np.mean([v.psnr for v in views])),
        "ssim": float(np.mean([v.ssim for v in views])),
        "lpips": None if lpips_model is None else float(np.mean([v.lpips for v in views])),
        "lpips_protocol": lpips_text,
        "evals_per_ray": res.stats["evals_per_ray"],
        "evals_per_ray_actual": res.stats["evals_per_ray_actual"],
        "train_minutes": float(state.get("train_seconds", 0.0)) / 60.0,
        "train_cpu_minutes": float(state.get("train_cpu_seconds", 0.0)) / 60.0,
        "steps": run.step,
        "views": res.stats["views"],
        "size": f"{res.stats['width']}x{res.stats['height']}",
    }


def time_frames(run_dirs: list[Path], rounds: int, threads: int) -> dict[str, list[float]]:
    """Wall-clock ms of one frame (test view 0) per method and round, interleaved: round r
    renders the methods starting from the r-th, so none always runs first or last."""
    import torch

    from autoint_cli.render.model import render_rays
    from autoint_cli.runs import open_run

    if threads:
        torch.set_num_threads(threads)
    runs = [open_run(d, torch.device("cpu")) for d in run_dirs]
    rays = [r.source.view("test", 0)[0] for r in runs]
    bgs = [r.source.background for r in runs]

    def frame(i: int) -> float:
        run = runs[i]
        t0 = time.perf_counter()
        render_rays(run.model, rays[i], bgs[i], run.cfg.render.chunk, run.options())
        return 1e3 * (time.perf_counter() - t0)

    for i in range(len(runs)):  # warm-up: one chunk each
        rays[i], full = rays[i][: runs[i].cfg.render.chunk], rays[i]
        frame(i)
        rays[i] = full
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
    nerf = rows.get("nerf")
    head = "| method | N | PSNR (dB) | SSIM | LPIPS | ms/frame | evals/ray nominal | evals/ray "
    head += "actual | steps | train CPU / wall min | speed-up vs NeRF [min–max] | ΔPSNR vs NeRF |"
    lines = [head, "|" + "---|" * 12]
    for r in rows.values():
        speed = "–"
        if "speedup" in r:
            lo, hi = r["speedup_range"]
            speed = f"{r['speedup']:.1f}× [{lo:.1f}–{hi:.1f}]"
        gap = f"{r['psnr'] - nerf['psnr']:+.2f}" if nerf else "–"
        lp = "–" if r.get("lpips") is None else f"{r['lpips']:.3f}"
        lines.append(
            f"| {r['method']} | {r['N'] or '–'} | {r['psnr']:.2f} | {r['ssim']:.3f} | {lp} "
            f"| {r['ms_per_frame']:.1f} | {r['evals_per_ray']} | {r['evals_per_ray_actual']:.1f} "
            f"| {r['steps']} | {r['train_cpu_minutes']:.1f} / {r['train_minutes']:.1f} "
            f"| {speed} | {gap} |"
        )
    return lines


def targets(rows: dict[str, dict]) -> list[str]:
    nerf, out = rows.get("nerf"), []
    if nerf is None:
        return out
    checks = [("autoint_N8", "speed", 15.0), ("autoint_N32", "speed", 4.0)]
    checks.append(("autoint_N32", "psnr", -2.0))
    for name, kind, bound in checks:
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


def worker_cmd(*extra: str) -> list[str]:
    return [sys.executable, __file__, *extra]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scene", nargs="?", help="a Blender or LLFF scene folder, or builtin")
    p.add_argument("--minutes", type=float, default=30.0, help="training budget per method")
    p.add_argument("--clock", choices=("cpu", "wall"), default="cpu", help="what --minutes counts")
    p.add_argument("--config", type=Path, help="default: configs/<format>/cpu.yaml")
    p.add_argument("--sections", type=int, nargs="+", default=[8, 16, 32], help="AutoInt N")
    p.add_argument("--no-nerf", action="store_true", help="skip the NeRF baseline")
    p.add_argument("--every", type=int, default=8, help="render every k-th test view")
    p.add_argument("--rounds", type=int, default=3, help="interleaved timing rounds")
    p.add_argument("--parallel", type=int, default=4, help="processes at a time (train, render)")
    p.add_argument("--threads", type=int, default=1, help="torch threads per process (0: all)")
    p.add_argument("--lpips", choices=("alex", "none"), default="alex")
    p.add_argument("--out", type=Path, help="default: runs/compare_<scene>")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--eval-only", action="store_true", help="skip training, render the runs")
    p.add_argument("--worker", type=Path, help=argparse.SUPPRESS)  # phase 2 of one run
    p.add_argument("--timing", type=Path, nargs="+", help=argparse.SUPPRESS)  # phase 3
    args = p.parse_args(argv)
    if args.worker:
        row = evaluate(args.worker, args.every, args.threads, args.lpips)
        (args.worker / "compare_row.json").write_text(json.dumps(row) + "\n")
        return 0
    if args.timing:
        print(json.dumps(time_frames(args.timing, args.rounds, args.threads)))
        return 0
    if args.scene is None:
        p.error("the scene folder is required")
    fmt = scene_format(args.scene)
    args.config = args.config or REPO / "configs" / fmt / "cpu.yaml"
    name = "builtin" if args.scene == "builtin" else Path(args.scene).resolve().name
    args.out = (args.out or Path("runs") / f"compare_{name}").resolve()
    args.out.mkdir(parents=True, exist_ok=True)
    todo = methods(args.sections, not args.no_nerf)
    if not args.eval_only:
        train_all(args, todo)
    print(f"rendering the test views (every {args.every}), {args.parallel} at a time", flush=True)
    jobs = []
    for m in todo:
        cmd = worker_cmd("--worker", str(args.out / m), "--every", str(args.every))
        cmd += ["--threads", str(args.threads), "--lpips", args.lpips]
        jobs.append(Job(m, cmd, args.out / f"{m}.eval.log", args.threads))
    run_parallel(jobs, args.parallel)
    rows = {m: json.loads((args.out / m / "compare_row.json").read_text()) for m in todo}
    print(f"timing one frame per method, {args.rounds} interleaved rounds", flush=True)
    load = os.getloadavg()[0]
    cmd = worker_cmd("--timing", *(str(args.out / m) for m in todo))
    done = subprocess.run(
        cmd + ["--rounds", str(args.rounds), "--threads", str(args.threads)],
        capture_output=True, text=True, env=thread_env(args.threads),
    )  # fmt: skip
    if done.returncode:
        sys.exit(f"timing failed:\n{done.stderr[-2000:]}")
    add_timing(rows, json.loads(done.stdout.strip().splitlines()[-1]))
    load = max(load, os.getloadavg()[0])
    first = next(iter(rows.values()))
    setting = (
        f"{name} ({fmt}, {first['size']}, {os.path.relpath(args.config, REPO)}"
        f"{' + ' + ' '.join(args.overrides) if args.overrides else ''}), "
        f"{args.minutes:g} {args.clock} min of training per method, --parallel {args.parallel} "
        f"--threads {args.threads}; test views every {args.every} ({first['views']} views), "
        f"{first['lpips_protocol']}; ms/frame: median of {args.rounds} interleaved rounds on "
        f"{args.threads} thread(s), load average up to {load:.1f}"
    )
    lines = table(rows) + [""] + targets(rows)
    text = "\n".join([f"Comparison: {setting}", "", *lines])
    print(text)
    (args.out / "table.md").write_text(text + "\n")
    (args.out / "results.json").write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
