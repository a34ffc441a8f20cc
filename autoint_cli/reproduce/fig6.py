"""``autoint reproduce fig6``: the supplement's Figure 6 at CPU scale — AutoInt on lego at
N = 2…64 (`runs.SPEED_SECTIONS`), with and without the sampling network, the same number of
training steps per run.

Vocabulary: a *run* is one (N, sampler on/off) setting, named by `run_name` (``N8_sampler``,
``N8_uniform``), trained in ``OUT/<name>``; its *row* is its evaluation (`evaluate`).

Phase 1 trains every run with ``autoint train`` (``train.steps`` = ``steps``, no wall-clock
limit; a finished run folder is resumed, so reused), ``parallel`` at a time (most expensive
first), each process with ``threads`` torch threads (`autoint_cli.jobs`). Phase 2 renders
every ``every``-th test view of each run in a worker process of its own (``autoint reproduce
fig6 --worker RUN`` → ``RUN/fig6_row.json``) with the integral renderer — runs with the sampler
also with uniform posts at the same N: what the learned posts alone are worth — and writes the
table in Fig. 6's layout beside the paper's rows and the PSNR-vs-N plot: ``OUT/table.md``,
``OUT/results.json`` (run name → row) and ``OUT/fig6.png``. `replot` redraws the plot alone.
"""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

from ..errors import UserError
from ..evaluation.tables import paper_tables
from ..fileio import read_json, save_figure, write_json, write_text
from ..jobs import Finished, Job, run_all
from ..runs import open_run

# The built-in scene: a tiny field without view input, box from the scene (plumbing only).
BUILTIN = [
    "data.path=builtin",
    "data.aabb=scene",
    "data.factor=1",
    "field.width=32",
    "field.layers=3",
    "field.position_bands=4",
    "field.orientation_bands=0",
    "field.sampler.width=32",
    "field.sampler.layers=3",
    "train.rays_per_step=256",
    "train.chunk=256",
]
ROW_FILE = "fig6_row.json"  # a worker's row, in the run folder


def run_name(n: int, sampler: bool) -> str:
    return f"N{n}_{'sampler' if sampler else 'uniform'}"


def plan(sections) -> dict[str, tuple[int, bool]]:
    """Run name → (N, sampler), the most expensive first (cost per step grows with N)."""
    runs = [(n, s) for n in sorted(sections, reverse=True) for s in (True, False)]
    return {run_name(n, s): (n, s) for n, s in runs}


def _autoint(*args: str) -> list[str]:
    return [sys.executable, "-m", "autoint_cli", *args]


def train_command(args, n: int, sampler: bool) -> list[str]:
    """``autoint train`` of one run; ``args``: the flags of ``autoint reproduce fig6``."""
    data = BUILTIN if args.scene == "builtin" else [f"data.path={args.data}"]
    items = [
        *data,
        f"field.n_sections={n}",
        f"field.sampler.kind={'paper' if sampler else 'uniform'}",
        *args.overrides,
        f"train.steps={args.steps}",
        "train.max_minutes=0",  # equal steps per run, not equal wall-clock
        f"train.ckpt_every={args.steps}",
        f"train.threads={args.threads}",
        "device=cpu",
    ]
    cmd = _autoint("train", str(args.config))
    return (
        cmd
        + [a for item in items for a in ("--set", item)]
        + [
            "--run-dir",
            str(args.out / run_name(n, sampler)),
        ]
    )


def train_all(args, runs: dict[str, tuple[int, bool]]) -> None:
    """`train_command` per run, ``args.parallel`` at a time; logs in OUT/NAME.log, each run's
    CPU time (seconds) in OUT/NAME.cpu."""
    jobs = [
        Job(name, train_command(args, n, s), args.out / f"{name}.log", args.threads)
        for name, (n, s) in runs.items()
    ]

    def started(job: Job) -> None:
        print(f"training {job.name} ({args.steps} steps) → {args.out / job.name}", flush=True)

    def finished(f: Finished) -> None:
        write_text(args.out / f"{f.job.name}.cpu", f"{f.cpu_seconds:.1f}\n")
        print(f"{f.job.name}: training finished (exit {f.returncode}, "
              f"{f.cpu_seconds / 60:.1f} CPU-min)", flush=True)  # fmt: skip

    run_all(jobs, args.parallel, started, finished)


def evaluate(run_dir: Path, every: int, threads: int) -> dict:
    """Test PSNR (mean over every ``every``-th view, integral renderer) of one trained run; with
    the sampler also the PSNR of the same weights rendered with uniform posts."""
    import torch

    if threads:
        torch.set_num_threads(threads)
    run = open_run(run_dir, torch.device("cpu"))
    sampler = run.spec.has_sampler(run.cfg)

    def mean_psnr(with_sampler: bool) -> float:
        only = [(run.sections, with_sampler)]
        (e,) = run.evaluate("test", every=every, save_float=True, only=only)
        return e.scene.psnr

    record = run_dir.parent / f"{run_dir.name}.cpu"  # written by `train_all`
    return {
        "N": run.cfg.field.n_sections,
        "sampler": sampler,
        "psnr": mean_psnr(sampler),
        "psnr_uniform_posts": mean_psnr(False) if sampler else None,
        "steps": run.step,
        "train_minutes": float(run.state.get("train_seconds", 0.0)) / 60.0,
        "train_cpu_minutes": float(record.read_text()) / 60.0 if record.is_file() else None,
        "views": len(range(0, run.source.num_views("test"), every)),
    }


def evaluate_all(args, runs: dict[str, tuple[int, bool]]) -> dict[str, dict]:
    """`evaluate` of every run in a worker process each (its memory is returned when it ends),
    ``args.parallel`` at a time; logs in OUT/NAME.eval.log."""
    flags = ["--every", str(args.every), "--threads", str(args.threads)]
    jobs = [
        Job(
            name,
            _autoint("reproduce", "fig6", "--worker", str(args.out / name), *flags),
            args.out / f"{name}.eval.log",
            args.threads,
        )
        for name in runs
    ]
    print(f"evaluating {len(jobs)} runs (every {args.every}th test view)", flush=True)
    run_all(jobs, args.parallel)
    return {name: read_json(args.out / name / ROW_FILE) for name in runs}


def paper_row() -> dict:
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
    the colours and markers of `autoint_cli.plot_style` (as ``autoint eval --speed``)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    # after the Agg backend is chosen: plot_style imports matplotlib (heavy, plots only)
    from ..plot_style import plain_log_ticks, variant_style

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
    for name in ("results.json", "table.md"):
        if not (out / name).is_file():
            raise UserError(f"{out / name}: not found (run without --replot first)")
    rows = read_json(out / "results.json")
    setting = (out / "table.md").read_text().splitlines()[0].removeprefix("Figure 6 (CPU): ")
    sections = sorted({r["N"] for r in rows.values()})
    return plot(rows, sections, out / "fig6.png", f"Figure 6 at CPU scale: {setting}")


def fig6(args) -> str:
    """Both phases (phase 2 only with ``args.eval_only``); writes the three outputs and returns
    the table's text. ``args``: the flags of ``autoint reproduce fig6``."""
    runs = plan(args.sections)
    if args.scene == "lego" and not (args.data / "transforms_train.json").is_file():
        raise UserError(f"{args.data}: not a NeRF-synthetic scene folder (give --data)")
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
    write_text(args.out / "table.md", text + "\n")
    write_json(args.out / "results.json", rows)
    plot(rows, sections, args.out / "fig6.png", f"Figure 6 at CPU scale: {setting}")
    return text
