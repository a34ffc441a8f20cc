#!/usr/bin/env python
"""The supplement's Figure 6 at CPU scale: AutoInt on lego at N = 2…64, with and without the
sampling network, the same number of training steps per run.

Phase 1 trains every (N, sampler on/off) with `autoint train` (``train.steps`` = ``--steps``,
no wall-clock limit; a finished run folder is reused), ``--parallel`` at a time (most expensive
first), each process with ``--threads`` torch threads. Phase 2 renders every ``--every``-th
test view of each run with the integral renderer (runs with the sampler also with uniform posts
at the same N: what the learned posts alone are worth) and writes the table in Fig. 6's layout
beside the paper's rows and the PSNR-vs-N plot.

    python scripts/fig6.py --steps 1000 --parallel 2 --threads 1
    python scripts/fig6.py --scene builtin --steps 5 --sections 2 4   # plumbing smoke
    python scripts/fig6.py --replot --out runs/fig6_lego      # redraw the plot only

Writes ``OUT/results.json``, ``OUT/table.md`` and ``OUT/fig6.png`` (OUT: ``runs/fig6_<scene>``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import textwrap
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # autoint_cli from this checkout
from autoint_cli.fileio import write_text  # noqa: E402
from autoint_cli.jobs import Finished, Job, run_jobs, thread_env  # noqa: E402
from autoint_cli.paths import data_root  # noqa: E402

# lego under the data root: $AUTOINT_DATA, else the checkout's datasets/ (`autoint download`).
LEGO = REPO / data_root() / "nerf_synthetic" / "lego"
# The built-in scene: a tiny field without view input, box from the scene (plumbing only).
BUILTIN = [
    "data.path=builtin",
    "data.aabb=scene",
    "data.factor=1",
    "field.width=32",
    "field.layers=3",
    "field.position_bands=4",
    "field.orientation_bands=0",
    "field.sampler_width=32",
    "field.sampler_layers=3",
    "train.rays_per_step=256",
    "train.chunk=256",
]
SECTIONS = [2, 4, 8, 16, 32, 64]


def run_name(n: int, sampler: bool) -> str:
    return f"N{n}_{'sampler' if sampler else 'uniform'}"


def plan(sections: list[int]) -> dict[str, tuple[int, bool]]:
    """Run name → (N, sampler), the most expensive first (cost per step grows with N)."""
    runs = [(n, s) for n in sorted(sections, reverse=True) for s in (True, False)]
    return {run_name(n, s): (n, s) for n, s in runs}


def train_command(args, n: int, sampler: bool) -> list[str]:
    data = BUILTIN if args.scene == "builtin" else [f"data.path={args.data}"]
    items = [
        *data,
        f"field.n_sections={n}",
        f"field.use_sampler={'true' if sampler else 'false'}",
        *args.overrides,
        f"train.steps={args.steps}",
        "train.max_minutes=0",  # equal steps per run, not equal wall-clock
        f"train.ckpt_every={args.steps}",
        f"train.threads={args.threads}",
        "device=cpu",
    ]
    cmd = [sys.executable, "-m", "autoint_cli.cli.main", "train", str(args.config)]
    for item in items:
        cmd += ["--set", item]
    return cmd + ["--run-dir", str(args.out / run_name(n, sampler))]


def train_all(args, runs: dict[str, tuple[int, bool]]) -> None:
    """`autoint train` per run, ``args.parallel`` processes at a time; logs in OUT/NAME.log,
    each run's CPU time (seconds) in OUT/NAME.cpu."""
    jobs = [
        Job(name, train_command(args, n, sampler), args.out / f"{name}.log", args.threads)
        for name, (n, sampler) in runs.items()
    ]

    def started(job: Job) -> None:
        print(f"training {job.name} ({args.steps} steps) → {args.out / job.name}", flush=True)

    def finished(f: Finished) -> None:
        write_text(args.out / f"{f.job.name}.cpu", f"{f.cpu_seconds:.1f}\n")
        print(f"{f.job.name}: training finished (exit {f.returncode}, "
              f"{f.cpu_seconds / 60:.1f} CPU-min)", flush=True)  # fmt: skip

    failed = [f.job.name for f in run_jobs(jobs, args.parallel, started, finished) if f.returncode]
    if failed:
        sys.exit(f"training failed for {', '.join(failed)} (see {args.out}/<name>.log)")


def evaluate(run_dir: Path, every: int, threads: int) -> dict:
    """Test PSNR (mean over every ``every``-th view, integral renderer) of one trained run; with
    the sampler also the PSNR of the same weights rendered with uniform posts."""
    import numpy as np
    import torch

    from autoint_cli.evaluation.metrics import psnr
    from autoint_cli.runs import open_run

    if threads:
        torch.set_num_threads(threads)
    device = torch.device("cpu")
    run = open_run(run_dir, device)
    state = run.state
    n, sampler = run.cfg.field.n_sections, run.cfg.field.use_sampler

    def mean_psnr(with_sampler: bool) -> float:
        res = run.render("test", every=every, sampler=with_sampler, reuse=True)
        return float(np.mean([psnr(np.clip(p, 0, 1), g) for p, g in zip(res.rgb, res.gt)]))

    return {
        "N": n,
        "sampler": sampler,
        "psnr": mean_psnr(sampler),
        "psnr_uniform_posts": mean_psnr(False) if sampler else None,
        "steps": run.step,
        "train_minutes": float(state.get("train_seconds", 0.0)) / 60.0,
        "train_cpu_minutes": _cpu_minutes(run_dir),
        "views": len(range(0, run.source.num_views("test"), every)),
    }


def evaluate_all(args, runs: dict[str, tuple[int, bool]]) -> dict[str, dict]:
    """`evaluate` of every run in a worker process each (its memory is returned when it ends),
    ``args.parallel`` at a time."""

    def work(name: str) -> dict:
        print(f"evaluating {name} (every {args.every}th test view)", flush=True)
        cmd = [sys.executable, __file__, "--worker", str(args.out / name)]
        cmd += ["--every", str(args.every), "--threads", str(args.threads)]
        done = subprocess.run(cmd, capture_output=True, text=True, env=thread_env(args.threads))
        if done.returncode:
            sys.exit(f"{name}: evaluation failed:\n{done.stderr[-2000:]}")
        return json.loads(done.stdout.strip().splitlines()[-1])

    with ThreadPoolExecutor(max(args.parallel, 1)) as pool:
        return dict(zip(runs, pool.map(work, runs), strict=True))


def _cpu_minutes(run_dir: Path) -> float | None:
    """CPU time of the run's last training process (written by `train_all`), in minutes."""
    record = run_dir.parent / f"{run_dir.name}.cpu"
    return float(record.read_text()) / 60.0 if record.is_file() else None


def paper_row() -> dict:
    from autoint_cli.evaluation.tables import paper_tables

    return paper_tables()["figure6"]


def table(rows: dict[str, dict], sections: list[int]) -> list[str]:
    """Fig. 6's layout: a column per N; our rows, the paper's rows, and the sampler's gain."""

    paper = paper_row()
    ours = {
        s: {n: rows[run_name(n, s)]["psnr"] for n in sections if run_name(n, s) in rows}
        for s in (False, True)
    }
    swapped = {n: rows[run_name(n, True)]["psnr_uniform_posts"] for n in ours[True]}
    theirs = {
        s: dict(zip(paper["sections"], paper[key], strict=True))
        for s, key in ((False, "without_sampler"), (True, "with_sampler"))
    }
    gain = {
        who: {n: v[True][n] - v[False][n] for n in sections if n in v[True] and n in v[False]}
        for who, v in (("ours", ours), ("paper", theirs))
    }
    body = [
        ("without sampling network (ours)", ours[False], ""),
        ("with sampling network (ours)", ours[True], ""),
        ("gain of the sampler (ours)", gain["ours"], "+"),
        ("with sampler, rendered with uniform posts", swapped, ""),
        ("without sampling network (paper)", theirs[False], ""),
        ("with sampling network (paper)", theirs[True], ""),
        ("gain of the sampler (paper)", gain["paper"], "+"),
    ]
    lines = [
        "| sections N | " + " | ".join(str(n) for n in sections) + " |",
        "|---|" + "---|" * len(sections),
    ]
    for label, values, sign in body:
        cells = [f"{values[n]:{sign}.2f}" if values.get(n) is not None else "–" for n in sections]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def plot(rows: dict[str, dict], sections: list[int], path: Path, title: str) -> Path:
    """PSNR against N (log₂ axis): ours with/without the sampler solid, the paper's dashed, in
    the colours and markers of `autoint_cli.evaluation.style` (as ``autoint eval --speed``)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    from autoint_cli.evaluation.style import plain_log_ticks, variant_style
    from autoint_cli.fileio import save_figure

    paper = paper_row()
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100, layout="constrained")
    for sampler in (True, False):
        label = "with sampling network" if sampler else "without sampling network"
        pts = [
            (n, rows[run_name(n, sampler)]["psnr"])
            for n in sections
            if run_name(n, sampler) in rows
        ]
        if pts:
            ax.plot(*zip(*pts, strict=True), label=f"{label} (ours)",
                    **variant_style("AutoInt", sampler))  # fmt: skip
        key = "with_sampler" if sampler else "without_sampler"
        ax.plot(paper["sections"], paper[key], label=f"{label} (paper, 800², days of GPU)",
                **variant_style("AutoInt", sampler, paper=True))  # fmt: skip
    ax.set_xscale("log", base=2)
    plain_log_ticks(ax.xaxis)
    ticks = sorted(set(sections) | set(paper["sections"]))
    ax.set_xticks(ticks, [str(n) for n in ticks])
    ax.set_xlabel("sections N")
    ax.set_ylabel("test PSNR (dB)")
    ax.set_title(textwrap.fill(title, 80), fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    save_figure(fig, path, dpi="figure", bbox_inches=None)
    return path


def replot(out: Path) -> Path:
    """``OUT/fig6.png`` again from ``OUT/results.json`` and the setting in ``OUT/table.md``
    (no training, no rendering)."""
    rows = json.loads((out / "results.json").read_text())
    setting = (out / "table.md").read_text().splitlines()[0].removeprefix("Figure 6 (CPU): ")
    sections = sorted({r["N"] for r in rows.values()})
    return plot(rows, sections, out / "fig6.png", f"Figure 6 at CPU scale: {setting}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1000, help="training steps of every run")
    p.add_argument("--scene", choices=("lego", "builtin"), default="lego")
    p.add_argument("--data", type=Path, default=LEGO, help="the lego folder (scene lego)")
    p.add_argument("--config", type=Path, help="default: configs/blender/cpu.yaml")
    p.add_argument("--sections", type=int, nargs="+", default=SECTIONS, help="N to train")
    p.add_argument("--every", type=int, default=8, help="evaluate every k-th test view")
    p.add_argument("--parallel", type=int, default=2, help="runs trained at the same time")
    p.add_argument("--threads", type=int, default=1, help="torch threads per process (0: all)")
    p.add_argument("--out", type=Path, help="default: runs/fig6_<scene>")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--dry-run", action="store_true", help="print the training commands only")
    p.add_argument("--eval-only", action="store_true", help="skip training, evaluate the runs")
    p.add_argument(
        "--replot", action="store_true", help="only redraw OUT/fig6.png from OUT/results.json"
    )
    p.add_argument("--worker", type=Path, help=argparse.SUPPRESS)  # phase 2 of one run
    args = p.parse_args(argv)
    if args.worker:
        print(json.dumps(evaluate(args.worker, args.every, args.threads)))
        return 0
    if args.steps < 1 or min(args.sections) < 1:
        p.error("--steps and --sections must be ≥ 1")
    args.config = args.config or REPO / "configs" / "blender" / "cpu.yaml"
    args.out = (args.out or Path("runs") / f"fig6_{args.scene}").resolve()
    if args.replot:
        if not (args.out / "results.json").is_file():
            sys.exit(f"{args.out / 'results.json'}: not found (run without --replot first)")
        print(f"wrote {replot(args.out)}")
        return 0
    runs = plan(args.sections)
    if args.dry_run:
        for n, sampler in runs.values():
            print(" ".join(train_command(args, n, sampler)))
        return 0
    if args.scene == "lego" and not (args.data / "transforms_train.json").is_file():
        sys.exit(f"{args.data}: not a NeRF-synthetic scene folder (give --data)")
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.eval_only:
        train_all(args, runs)
    rows = evaluate_all(args, runs)
    sections = sorted(args.sections)
    setting = (
        f"{args.scene}, {args.steps} steps per run, test PSNR over every {args.every}th view "
        f"({next(iter(rows.values()))['views']} views), integral renderer"
    )
    text = "\n".join([f"Figure 6 (CPU): {setting}", "", *table(rows, sections)])
    print(text)
    write_text(args.out / "table.md", text + "\n")
    write_text(args.out / "results.json", json.dumps(rows, indent=2) + "\n")
    plot(rows, sections, args.out / "fig6.png", f"Figure 6 at CPU scale: {setting}")
    print(f"wrote {args.out / 'table.md'}, {args.out / 'results.json'}, {args.out / 'fig6.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
