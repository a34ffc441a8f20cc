"""``autoint reproduce consistency``: two studies beyond the paper — remedies for the
training/rendering mismatch, and the N-agnostic (quantile) sampler against per-N paper
samplers and uniform posts. The measurement itself is `autoint_cli.evaluation.consistency`.

``remedies``: trains the paper's method and each remedy (`REMEDIES`) for the same CPU-time
budget (``train.clock=cpu``, ``minutes`` CPU-minutes each, 1 thread), then reports per run the
fraction of sections with ΔΦσ < 0, the PSNR of the grad-mode (training) render against the
integral (test-time) render on the test views, the test PSNR (integral render) and the steps.

``sampler``: one quantile-sampler model (trained with N drawn per step from ``draw``, equal
steps to the per-N runs) rendered at every ``sections`` N with its sampler and with uniform
posts, beside per-N paper-sampler runs (``per_n``: a folder holding ``N<k>_sampler`` run
folders, e.g. ``autoint reproduce fig6``'s output, whose ``results.json`` is read when there;
else trained here).

Run folders are reused when finished (``autoint train`` resumes); writes ``OUT/table.md`` and
``OUT/results.json``. ``args`` below: the flags of ``autoint reproduce consistency``.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

from ..errors import UserError
from ..evaluation.consistency import run_consistency
from ..fileio import read_json, write_json, write_text
from ..jobs import Job, run_jobs
from ..runs import open_run

SCENES = {"builtin": "builtin", "lego": "blender/cpu"}  # scene → preset
REMEDIES = {  # run name → overrides: the paper's method and each remedy
    "paper": [],
    "negative_penalty": ["field.negative_penalty=1.0"],
    "integral_loss": ["field.integral_loss=true"],
}
SAMPLER_SECTIONS = [4, 8, 16, 32, 64]  # sampler: the default N (the paper's sampler needs N ≥ 4)


def _scene(args) -> list[str]:
    return [f"data.path={args.data}"] if args.scene == "lego" else []


def train(args, run_dir: Path, overrides: list[str]) -> None:
    """``autoint train`` of one run folder on 1 thread, its output appended to OUT/NAME.log."""
    cmd = [sys.executable, "-m", "autoint_cli", "train", SCENES[args.scene]]
    cmd += ["--run-dir", str(run_dir)]
    for item in [*_scene(args), *overrides, "train.threads=1", "device=cpu"]:
        cmd += ["--set", item]
    print("$", shlex.join(cmd), flush=True)
    log = run_dir.parent / f"{run_dir.name}.log"
    if run_jobs([Job(run_dir.name, cmd, log, threads=1)], 1)[0].returncode:
        raise UserError(f"{run_dir}: training failed (see {log})")


def open_cpu_run(run_dir: Path):
    import torch

    torch.set_num_threads(1)
    return open_run(run_dir, torch.device("cpu"))


def test_psnr(run, every: int, n: int, sampler: bool) -> float:
    """Mean test PSNR of the integral render at ``n`` sections, with the sampler or uniform."""
    (e,) = run.evaluate("test", every=every, save_float=True, only=[(n, sampler)])
    return e.scene.psnr


def remedies(args) -> tuple[dict, list[str]]:
    """The remedies study: run name → consistency report and test PSNR; the table's lines."""
    import torch

    budget = ["train.clock=cpu", f"train.max_minutes={args.minutes}"]  # the config's steps
    n_set = [f"field.n_sections={args.sections[0]}"] if args.sections else []
    rows = {}
    for name, overrides in [*REMEDIES.items(), *((extra, None) for extra in args.extra)]:
        run_dir = args.out / name
        if not args.no_train and overrides is not None:
            train(args, run_dir, [*n_set, *overrides, *budget])
        run = open_cpu_run(run_dir)
        report = run_consistency(run, "test", args.every, torch.device("cpu"))
        if report is None:
            raise UserError(f"{run_dir}: no integral render to check (an AutoInt run is needed)")
        n = run.cfg.field.n_sections
        rows[name] = {
            **report,
            "test_psnr": test_psnr(run, args.every, n, run.spec.has_sampler(run.cfg)),
        }
    lines = [
        f"Remedies, {args.scene}, N={n}, {args.minutes} CPU-minutes each (1 thread), "
        f"every {args.every}-th test view",
        "",
        "| method | ΔΦσ < 0 sections | grad vs integral render (dB) | test PSNR (dB) | steps |",
        "|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        lines.append(
            f"| {name} | {100 * r['negative_fraction']:.1f} % | {r['grad_integral_psnr']:.2f} | "
            f"{r['test_psnr']:.2f} | {r['step']} |"
        )
    return rows, lines


def sampler(args) -> tuple[dict, list[str]]:
    """The sampler study: N → PSNR of the quantile model (sampler, uniform) and of the per-N
    paper sampler; the table's lines."""
    steps = [f"train.steps={args.steps}", "train.max_minutes=0"]
    sections = args.sections or SAMPLER_SECTIONS
    lo, hi = args.draw
    agnostic = args.out / "quantile"
    if not args.no_train:
        draw = [
            f"field.n_sections={args.trained_n}",  # only the default N of its renders
            f"field.train_sections_min={lo}",
            f"field.train_sections_max={hi}",
        ]
        train(args, agnostic, ["field.sampler.kind=quantile", *draw, *steps])
    run = open_cpu_run(agnostic)
    rows = {
        n: {"quantile": test_psnr(run, args.every, n, True),
            "uniform": test_psnr(run, args.every, n, False)}
        for n in sections
    }  # fmt: skip
    per_n_dir = args.per_n or args.out
    # `autoint reproduce fig6`'s results (the same views when --every matches), else evaluated
    fig6 = per_n_dir / "results.json"
    fig6 = read_json(fig6) if fig6.is_file() else {}
    for n in sections:
        folder = per_n_dir / f"N{n}_sampler"
        if folder.name in fig6:
            rows[n]["per_n"] = fig6[folder.name]["psnr"]
            continue
        if not args.per_n and not args.no_train:
            train(args, folder, [f"field.n_sections={n}", *steps])
        if (folder / "config.yaml").is_file():
            rows[n]["per_n"] = test_psnr(open_cpu_run(folder), args.every, n, True)
    lines = [
        f"N-agnostic sampler, {args.scene}: one quantile model ({args.steps} steps, N drawn "
        f"from {lo}..{hi}) vs per-N paper samplers ({args.steps} steps each); test PSNR (dB), "
        f"every {args.every}-th test view",
        "",
        "| N | quantile sampler | same model, uniform posts | per-N paper sampler | vs per-N |",
        "|---|---|---|---|---|",
    ]
    for n, r in rows.items():
        per_n = r.get("per_n")
        gap = f"{r['quantile'] - per_n:+.2f}" if per_n is not None else "–"
        cell = f"{per_n:.2f}" if per_n is not None else "–"
        lines.append(f"| {n} | {r['quantile']:.2f} | {r['uniform']:.2f} | {cell} | {gap} |")
    return rows, lines


def study(args) -> str:
    """``args.study`` (remedies or sampler); writes OUT/results.json and OUT/table.md and
    returns the table's text."""
    if args.scene == "lego" and not (args.data / "transforms_train.json").is_file():
        raise UserError(f"{args.data}: not a NeRF-synthetic scene folder (give --data)")
    args.out.mkdir(parents=True, exist_ok=True)
    rows, lines = (remedies if args.study == "remedies" else sampler)(args)
    write_json(args.out / "results.json", rows)
    write_text(args.out / "table.md", "\n".join(lines) + "\n")
    return "\n".join(lines)
