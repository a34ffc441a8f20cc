#!/usr/bin/env python
"""Two studies beyond the paper: remedies for the training/rendering mismatch, and the N-agnostic
(quantile) sampler against per-N paper samplers and uniform posts.

``remedies``: trains the paper's method and each remedy for the same CPU-time budget
(``train.clock=cpu``, ``--minutes`` CPU-minutes each, 1 thread), then reports per run the
fraction of sections with ΔΦσ < 0, the PSNR of the grad-mode (training) render against the
integral (test-time) render on the test views, the test PSNR (integral render) and the steps.

``sampler``: one quantile-sampler model (trained with N drawn per step from ``--draw``, equal
steps to the per-N runs) rendered at every ``--sections`` N with its sampler and with uniform
posts, beside per-N paper-sampler runs (``--per-n DIR`` holding ``N<k>_sampler`` run folders,
e.g. scripts/fig6.py's output, else trained here).

    python scripts/consistency.py remedies --scene builtin --minutes 2
    python scripts/consistency.py remedies --scene lego --minutes 3 --sections 8
    python scripts/consistency.py sampler --scene lego --steps 500 --per-n runs/fig6_lego

Run folders are reused when finished (``autoint train`` resumes); writes OUT/table.md and
OUT/results.json (OUT: runs/consistency_<mode>_<scene>). The lego scene is read from the data
root (``datasets/nerf_synthetic/lego``, or ``AUTOINT_DATA``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # run from a checkout without installing
from autoint_cli.paths import data_root  # noqa: E402

LEGO = REPO / data_root() / "nerf_synthetic" / "lego"
SCENES = {  # scene → (config, overrides)
    "builtin": ("configs/builtin.yaml", []),
    "lego": ("configs/blender/cpu.yaml", [f"data.path={LEGO}"]),
}
REMEDIES = {  # run name → overrides: the paper's method and each remedy
    "paper": [],
    "negative_penalty": ["field.negative_penalty=1.0"],
    "integral_loss": ["field.integral_loss=true"],
}


def train(config: str, run_dir: Path, overrides: list[str]) -> None:
    cmd = [sys.executable, "-m", "autoint_cli.cli.main", "train", config, "--run-dir", str(run_dir)]
    for item in [*overrides, "train.threads=1", "device=cpu"]:
        cmd += ["--set", item]
    print("$", " ".join(cmd), flush=True)
    with open(run_dir.parent / f"{run_dir.name}.log", "a") as log:
        subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, check=True, cwd=REPO)


def open_cpu_run(run_dir: Path):
    import torch

    from autoint_cli.runs import open_run

    torch.set_num_threads(1)
    return open_run(run_dir, torch.device("cpu"))


def test_psnr(run, every: int, n: int, sampler: bool) -> float:
    """Mean test PSNR of the integral render at ``n`` sections, with the sampler or uniform."""
    import numpy as np

    from autoint_cli.evaluation.metrics import psnr

    res = run.render("test", n, sampler, every, reuse=True)
    return float(np.mean([psnr(np.clip(p, 0, 1), g) for p, g in zip(res.rgb, res.gt, strict=True)]))


def remedies(args) -> tuple[dict, list[str]]:
    import torch

    from autoint_cli.evaluation.consistency import run_consistency

    config, scene = SCENES[args.scene]
    budget = ["train.clock=cpu", f"train.max_minutes={args.minutes}"]  # the config's steps
    rows, lines = {}, []
    for name, overrides in [*REMEDIES.items(), *((extra, None) for extra in args.extra)]:
        run_dir = args.out / name
        if not args.no_train and overrides is not None:
            sections = [f"field.n_sections={args.sections}"] if args.sections else []
            train(config, run_dir, [*scene, *sections, *overrides, *budget])
        run = open_cpu_run(run_dir)
        report = run_consistency(run, "test", args.every, torch.device("cpu"))
        n = run.cfg.field.n_sections
        rows[name] = {
            **report,
            "test_psnr": test_psnr(run, args.every, n, run.cfg.field.use_sampler),
        }
    lines.append(
        f"Remedies, {args.scene}, N={n}, {args.minutes} CPU-minutes each (1 thread), "
        f"every {args.every}-th test view"
    )
    lines += [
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
    config, scene = SCENES[args.scene]
    steps = [f"train.steps={args.steps}", "train.max_minutes=0"]
    lo, hi = args.draw
    agnostic = args.out / "quantile"
    if not args.no_train:
        draw = [
            f"field.n_sections={args.trained_n}",  # only the default N of its renders
            f"field.train_sections_min={lo}",
            f"field.train_sections_max={hi}",
        ]
        train(config, agnostic, [*scene, "field.sampler=quantile", *draw, *steps])
    run = open_cpu_run(agnostic)
    rows = {
        n: {"quantile": test_psnr(run, args.every, n, True),
            "uniform": test_psnr(run, args.every, n, False)}
        for n in args.sections
    }  # fmt: skip
    per_n_dir = Path(args.per_n) if args.per_n else args.out
    # scripts/fig6.py's results (same views when --every matches its --every), else evaluated
    fig6 = per_n_dir / "results.json"
    fig6 = json.loads(fig6.read_text()) if fig6.is_file() else {}
    for n in args.sections:
        folder = per_n_dir / f"N{n}_sampler"
        if folder.name in fig6:
            rows[n]["per_n"] = fig6[folder.name]["psnr"]
            continue
        if not args.per_n and not args.no_train:
            train(config, folder, [*scene, f"field.n_sections={n}", *steps])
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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("mode", choices=("remedies", "sampler"))
    p.add_argument("--scene", choices=sorted(SCENES), default="builtin")
    p.add_argument("--minutes", type=float, default=2.0, help="remedies: CPU-minutes per run")
    p.add_argument("--sections", type=int, nargs="+", default=None, help="N (sampler: a list)")
    p.add_argument("--steps", type=int, default=500, help="sampler: steps per run")
    p.add_argument("--draw", type=int, nargs=2, default=(4, 16), help="sampler: N range")
    p.add_argument("--trained-n", type=int, default=8, help="sampler: the model's default N")
    p.add_argument("--per-n", help="sampler: folder with N<k>_sampler runs (else trained)")
    p.add_argument("--every", type=int, default=8, help="every k-th test view")
    p.add_argument("--extra", nargs="*", default=[], help="remedies: more run folders in OUT")
    p.add_argument("--no-train", action="store_true", help="evaluate existing runs only")
    p.add_argument("--out", type=Path, help="default: runs/consistency_<mode>_<scene>")
    args = p.parse_args()
    args.out = args.out or REPO / "runs" / f"consistency_{args.mode}_{args.scene}"
    args.out.mkdir(parents=True, exist_ok=True)
    if args.mode == "remedies":
        args.sections = args.sections[0] if args.sections else None
        rows, lines = remedies(args)
    else:
        args.sections = args.sections or [4, 8, 16, 32, 64]
        rows, lines = sampler(args)
    (args.out / "results.json").write_text(json.dumps(rows, indent=2) + "\n")
    (args.out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
