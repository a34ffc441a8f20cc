"""``autoint compare --merge OUT…``: several `compare` outputs (scenes × seeds) as one table.

Each OUT is one ``autoint compare`` output folder (``results.json``, ``table.md``, a run folder
per method). Its scene is the one its ``table.md`` names, a method's seed the ``train.seed`` of
its run's ``config.yaml``. Per scene and method the merge gives the seeds, the mean PSNR with its
min–max over seeds, SSIM, LPIPS, ms/frame and the speed-up over NeRF + occupancy grid where
the same OUT trained that row; then the frontier's target (`compare.targets`) per OUT, and
across seeds: the AutoInt method whose every seed reaches NeRF + occupancy grid's PSNR of
that seed, fastest first.

Example::

    autoint compare --merge runs/cmp_lego_s0 runs/cmp_lego_s1 runs/cmp_fern_s0 runs/cmp_fern_s1
"""

from __future__ import annotations

import statistics
from collections import defaultdict
from pathlib import Path

import yaml

from ..errors import UserError
from ..fileio import read_json
from .compare import NERF_OCC, NERF_ROWS, targets


def load(out: Path) -> tuple[str, dict[str, dict]]:
    """(scene, method → row) of one compare output; each row with its ``seed``."""
    table, results = out / "table.md", out / "results.json"
    for path in (table, results):
        if not path.is_file():
            raise UserError(f"{path}: not found (expected an `autoint compare` output folder)")
    first = table.read_text().splitlines()[0]
    if not first.startswith("Comparison: "):
        raise UserError(f"{table}: not a compare table (its first line names the scene)")
    scene = first.removeprefix("Comparison: ").split(" ", 1)[0]
    rows = read_json(results)
    for name, row in rows.items():
        config = out / name / "config.yaml"
        data = yaml.safe_load(config.read_text()) if config.is_file() else {}
        row["seed"] = int((data or {}).get("train", {}).get("seed", 0))
    return scene, rows


def _spread(values: list[float], digits: int) -> str:
    mean = statistics.fmean(values)
    if len(values) == 1:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} [{min(values):.{digits}f}–{max(values):.{digits}f}]"


def merge(outs: list[Path]) -> str:
    """The merged Markdown: a table per scene, the targets per output and across seeds."""
    by_scene: dict[str, list[tuple[Path, dict[str, dict]]]] = defaultdict(list)
    for out in outs:
        scene, rows = load(out)
        by_scene[scene].append((out, rows))
    lines = []
    for scene, runs in by_scene.items():
        methods: dict[str, list[dict]] = defaultdict(list)
        for _, rows in runs:
            for name, row in rows.items():
                methods[name].append(row)
        lines += [
            f"## {scene}", "",
            "| method | N | seeds | PSNR mean [min–max] | SSIM | LPIPS | ms/frame | evals/ray "
            "actual | × vs NeRF+occ | ΔPSNR vs NeRF+occ (same seed) |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]  # fmt: skip
        occ = {r["seed"]: r for r in methods.get(NERF_OCC, [])}
        for name, rows in methods.items():
            speed = [r[f"speedup_{NERF_OCC}"] for r in rows if f"speedup_{NERF_OCC}" in r]
            gaps = [r["psnr"] - occ[r["seed"]]["psnr"] for r in rows if r["seed"] in occ]
            lpips = [r["lpips"] for r in rows if r.get("lpips") is not None]
            lines.append(
                f"| {rows[0]['method']} | {rows[0]['N'] or '–'} "
                f"| {', '.join(str(r['seed']) for r in rows)} "
                f"| {_spread([r['psnr'] for r in rows], 2)} "
                f"| {_spread([r['ssim'] for r in rows], 3)} "
                f"| {_spread(lpips, 3) if lpips else '–'} "
                f"| {_spread([r['ms_per_frame'] for r in rows], 1)} "
                f"| {_spread([r['evals_per_ray_actual'] for r in rows], 1)} "
                f"| {_spread(speed, 1) + '×' if speed else '–'} "
                f"| {_spread(gaps, 2) if gaps and name != NERF_OCC else '–'} |"
            )
        lines += ["", *(f"- {out.name}: {t}" for out, rows in runs for t in targets(rows))]
        lines += ["", f"- across seeds: {ahead(methods)}", ""]
    return "\n".join(lines).rstrip() + "\n"


def ahead(methods: dict[str, list[dict]]) -> str:
    """The frontier's target across seeds: the fastest AutoInt method that reaches NeRF +
    occupancy grid's PSNR in every seed both were trained with, and its smallest speed-up."""
    occ = {r["seed"]: r for r in methods.get(NERF_OCC, [])}
    if not occ:
        return "no NeRF + occupancy grid row"
    best, reached = None, []
    for name, rows in methods.items():
        paired = [r for r in rows if r["seed"] in occ]
        if name in NERF_ROWS or not paired:
            continue
        gaps = [r["psnr"] - occ[r["seed"]]["psnr"] for r in paired]
        speed = min(r[f"speedup_{NERF_OCC}"] for r in paired)
        if min(gaps) >= 0:
            reached.append((speed, name, len(paired)))
        if best is None or statistics.fmean(gaps) > best[0]:
            best = (statistics.fmean(gaps), name, speed, len(paired))
    if reached:
        speed, name, seeds = max(reached)
        verdict = "PASS" if speed >= 3 else "MISS"
        return (
            f"{verdict}: {name} reaches NeRF + occupancy grid's PSNR in all {seeds} seed(s), "
            f"at least {speed:.1f}× faster (target ≥ 3×)"
        )
    if best is None:
        return "no AutoInt row shares a seed with NeRF + occupancy grid"
    gap, name, speed, seeds = best
    return (
        f"MISS: no AutoInt method reaches NeRF + occupancy grid's PSNR in every seed (closest: "
        f"{name}, {gap:+.2f} dB mean over {seeds} seed(s), at least {speed:.1f}× its speed)"
    )
