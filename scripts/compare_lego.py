#!/usr/bin/env python
"""Issue 5's comparison: AutoInt N=8/16/32 and the NeRF baseline, same wall-clock budget each.

Phase 1 trains every method with `autoint train` (``train.max_minutes`` = ``--minutes``; a run
folder that already spent its budget is reused), ``--parallel`` at a time, each process with
``--threads`` torch threads. Phase 2 then renders every ``--every``-th test view of each method
one after the other (nothing else running, same threads) and prints the table: PSNR (mean over
views), ms/frame, network evaluations per ray (nominal and actual: box misses and early
termination), training wall-clock and steps, and the speed ratios against NeRF with the
issue's targets (N=8 ≥ 15× faster per frame, N=32 ≥ 4×, N=32 within 2 dB of NeRF).

    python scripts/compare_lego.py --minutes 30 --parallel 2 --threads 1 --every 8
    python scripts/compare_lego.py --scene builtin --minutes 0.1 --every 2   # plumbing smoke

Writes ``OUT/results.json`` and ``OUT/table.md`` (OUT: ``runs/compare_<scene>``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# Default lego folder: ../shared/data next to the repository (the project's layout), else data/.
CANDIDATES = [REPO.parent / "shared" / "data", REPO / "data"]
LEGO = next((c for c in CANDIDATES if c.is_dir()), CANDIDATES[0]) / "nerf_synthetic" / "lego"
# The built-in scene is small and Lambertian: a tiny NeRF without view input, box from the scene.
BUILTIN = [
    "data.path=builtin",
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


def methods(sections: list[int], nerf: bool) -> dict[str, list[str]]:
    out = {f"autoint_N{n}": [f"field.n_sections={n}"] for n in sections}
    if nerf:
        out["nerf"] = ["model=nerf"]
    return out


def overrides(args, extra: list[str]) -> list[str]:
    data = BUILTIN if args.scene == "builtin" else [f"data.path={args.data}"]
    return [
        *data,
        *extra,
        *args.overrides,
        f"train.max_minutes={args.minutes}",
        f"train.threads={args.threads}",
        "device=cpu",
    ]


def env(threads: int) -> dict:
    e = dict(os.environ)
    if threads:
        e["OMP_NUM_THREADS"] = str(threads)
    return e


def train_all(args, todo: dict[str, list[str]]) -> None:
    """`autoint train` per method, ``args.parallel`` processes at a time; logs in OUT/NAME.log."""
    running: list[tuple[str, subprocess.Popen, object]] = []
    queue = list(todo.items())
    failed = []
    while queue or running:
        while queue and len(running) < args.parallel:
            name, extra = queue.pop(0)
            cmd = [sys.executable, "-m", "autoint_cli.cli.main", "train", str(args.config)]
            for item in overrides(args, extra):
                cmd += ["--set", item]
            cmd += ["--run-dir", str(args.out / name)]
            log = open(args.out / f"{name}.log", "a")  # noqa: SIM115 — closed when it ends
            print(f"training {name} ({args.minutes:g} min) → {args.out / name}", flush=True)
            out = {"stdout": log, "stderr": subprocess.STDOUT}
            proc = subprocess.Popen(cmd, **out, env=env(args.threads))
            running.append((name, proc, log))
        time.sleep(0.5)
        for item in list(running):
            name, proc, log = item
            if proc.poll() is not None:
                running.remove(item)
                log.close()
                if proc.returncode:
                    failed.append(name)
                print(f"{name}: training finished (exit {proc.returncode})", flush=True)
    if failed:
        sys.exit(f"training failed for {', '.join(failed)} (see {args.out}/<name>.log)")


def evaluate(run_dir: Path, every: int, threads: int) -> dict:
    """Render the test split of one trained run (in this process) → one row of the table."""
    import numpy as np
    import torch

    from autoint_cli.metrics import psnr_from_mse as psnr
    from autoint_cli.training.run import load_run, scene_source
    from autoint_cli.training.views import build_model, render_split

    if threads:
        torch.set_num_threads(threads)
    device = torch.device("cpu")
    cfg, state = load_run(str(run_dir))
    model = build_model(cfg, state, device)
    source = scene_source(cfg)
    res = render_split(
        model, cfg, source, "test", run_dir / "renders" / "test", device, every, step=state["step"]
    )  # the step lets `autoint eval` reuse these renders
    s = res.stats
    per_view = [psnr(float(np.mean((a - b) ** 2))) for a, b in zip(res.rgb, res.gt, strict=True)]
    return {
        "method": "NeRF" if cfg.model == "nerf" else "AutoInt",
        "N": cfg.field.n_sections if cfg.model == "autoint" else None,
        "psnr": float(np.mean(per_view)),
        "ms_per_frame": s["ms_per_frame_mean"],
        "evals_per_ray": s["evals_per_ray"],
        "evals_per_ray_actual": s["evals_per_ray_actual"],
        "train_minutes": float(state.get("train_seconds", 0.0)) / 60.0,
        "steps": int(state["step"]),
        "views": s["views"],
        "size": f"{s['width']}x{s['height']}",
    }


def table(rows: dict[str, dict]) -> list[str]:
    nerf = rows.get("nerf")
    head = "| method | N | PSNR (dB) | ms/frame | evals/ray nominal | evals/ray actual "
    head += "| train min | steps | speed-up vs NeRF | ΔPSNR vs NeRF |"
    lines = [head, "|" + "---|" * 10]
    for r in rows.values():
        speed = f"{nerf['ms_per_frame'] / r['ms_per_frame']:.1f}×" if nerf else "–"
        gap = f"{r['psnr'] - nerf['psnr']:+.2f}" if nerf else "–"
        lines.append(
            f"| {r['method']} | {r['N'] or '–'} | {r['psnr']:.2f} | {r['ms_per_frame']:.1f} "
            f"| {r['evals_per_ray']} | {r['evals_per_ray_actual']:.1f} "
            f"| {r['train_minutes']:.1f} | {r['steps']} | {speed} | {gap} |"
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
            v = nerf["ms_per_frame"] / r["ms_per_frame"]
            ok, what = v >= bound, f"{name} renders {v:.1f}× faster than NeRF (target ≥ {bound:g}×)"
        else:
            v = r["psnr"] - nerf["psnr"]
            ok, what = v >= bound, f"{name} PSNR {v:+.2f} dB vs NeRF (target ≥ {bound:+g} dB)"
        out.append(f"{'PASS' if ok else 'MISS'}: {what}")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=30.0, help="training wall-clock per method")
    p.add_argument("--scene", choices=("lego", "builtin"), default="lego")
    p.add_argument("--data", type=Path, default=LEGO, help="the lego folder (scene lego)")
    p.add_argument("--config", type=Path, help="default: configs/blender/lego_cpu.yaml")
    p.add_argument("--sections", type=int, nargs="+", default=[8, 16, 32], help="AutoInt N")
    p.add_argument("--no-nerf", action="store_true", help="skip the NeRF baseline")
    p.add_argument("--every", type=int, default=8, help="render every k-th test view")
    p.add_argument("--parallel", type=int, default=1, help="methods trained at the same time")
    p.add_argument("--threads", type=int, default=0, help="torch threads per process (0: all)")
    p.add_argument("--out", type=Path, help="default: runs/compare_<scene>")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--eval-only", action="store_true", help="skip training, render the runs")
    p.add_argument("--worker", type=Path, help=argparse.SUPPRESS)  # phase 2 of one run
    args = p.parse_args(argv)
    if args.worker:
        print(json.dumps(evaluate(args.worker, args.every, args.threads)))
        return 0
    args.config = args.config or REPO / "configs" / "blender" / "lego_cpu.yaml"
    args.out = (args.out or Path("runs") / f"compare_{args.scene}").resolve()
    args.out.mkdir(parents=True, exist_ok=True)
    if args.scene == "lego" and not (args.data / "transforms_train.json").is_file():
        sys.exit(f"{args.data}: not a NeRF-synthetic scene folder (give --data)")
    todo = methods(args.sections, not args.no_nerf)
    if not args.eval_only:
        train_all(args, todo)
    rows = {}
    for name in todo:  # one at a time: timings see an otherwise idle machine
        print(f"rendering {name} (every {args.every}th test view)", flush=True)
        cmd = [sys.executable, __file__, "--worker", str(args.out / name)]
        cmd += ["--every", str(args.every), "--threads", str(args.threads)]
        done = subprocess.run(cmd, capture_output=True, text=True, env=env(args.threads))
        if done.returncode:
            sys.exit(f"{name}: rendering failed:\n{done.stderr[-2000:]}")
        rows[name] = json.loads(done.stdout.strip().splitlines()[-1])
    lines = table(rows) + [""] + targets(rows)
    setting = (
        f"{args.scene}, {args.minutes:g} min per method, --parallel {args.parallel} "
        f"--threads {args.threads}, every {args.every}th test view"
    )
    text = "\n".join([f"Comparison: {setting}", "", *lines])
    print(text)
    (args.out / "table.md").write_text(text + "\n")
    (args.out / "results.json").write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
