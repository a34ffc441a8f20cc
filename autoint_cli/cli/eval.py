"""``autoint eval RUN…``: PSNR/SSIM/LPIPS tables in the paper's layout, and speed vs error."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from rich.console import Console

from .. import distributed
from ..device import pick_device
from ..errors import UserError
from ..evaluation import (
    aggregate,
    matmul_gflops,
    plot_speed,
    print_rich,
    scene_tables,
    speed_markdown,
    to_latex,
    to_markdown,
    write_csv,
    write_metrics_json,
    write_speed_csv,
)
from ..evaluation.consistency import run_consistency
from ..evaluation.evaluate import protocol_for, scoring_tools
from ..evaluation.views import split_views
from ..fileio import write_json, write_text
from ..progress import Progress
from ..runs import SPEED_SECTIONS, open_run, variants
from ..stamps import stamp_sentence, stamps
from . import preflight
from .render import MAX_SECTIONS, check_out, check_range


def _ints(text: str) -> list[int]:
    try:
        values = [int(x) for x in text.split(",") if x]
    except ValueError:
        raise UserError(f"--sections {text!r}: expected comma-separated integers") from None
    if not values or min(values) < 1 or max(values) > MAX_SECTIONS:
        raise UserError(f"--sections {text!r}: sections must be in 1..{MAX_SECTIONS}")
    return values


def register(sub) -> None:
    p = sub.add_parser(
        "eval",
        help="metric tables (PSNR/SSIM/LPIPS) and speed against error",
        description="Render and score one or more trained runs: per-view and per-scene "
        "PSNR/SSIM/LPIPS in the paper's table layout (metrics.json, CSV, Markdown, LaTeX); "
        "with --speed, render time against error over N (Figure 6).",
    )
    p.add_argument("runs", nargs="+", help="run folders (made by autoint train)")
    p.add_argument(
        "--sections",
        help="N to evaluate, e.g. 8,16,32 (default: each run's N; with --speed: "
        f"{','.join(map(str, SPEED_SECTIONS))})",
    )
    p.add_argument(
        "--split", default="test", choices=("test", "val", "train"), help="views to score"
    )
    p.add_argument("--every", type=int, default=1, help="evaluate every k-th view")
    p.add_argument(
        "--lpips",
        default="alex",
        choices=("alex", "vgg", "none"),
        help="LPIPS backbone (AlexNet as nerfstudio, VGG as NeRF)",
    )
    p.add_argument("--compare", choices=("paper",), help="add the published rows (default: none)")
    p.add_argument(
        "--speed",
        action="store_true",
        help="sweep N with and without the sampling network (Figure 6); renders anew, so "
        "every ms/frame is timed now under the same conditions",
    )
    p.add_argument(
        "--no-reuse",
        action="store_true",
        help="always render anew (reused renders give the same metrics: their float colours)",
    )
    p.add_argument(
        "--save-images",
        action="store_true",
        help="per view: ground truth, prediction, error heat map and gt|pred|error strip "
        "(PNG, OUT/images/<run>/<setting>/)",
    )
    p.add_argument(
        "--save-float",
        action="store_true",
        help="keep the float colours (rgb_XXX.npy, 7.7 MB per 800x800 view) in the render "
        "folder, so that a later eval reuses the render instead of rendering again",
    )
    p.add_argument(
        "--consistency",
        action="store_true",
        help="AutoInt: negative-section fraction and grad-mode vs integral PSNR (consistency.json)",
    )
    p.add_argument("--out", help="output folder (default: RUN/eval for one run, else eval/)")
    p.add_argument("--device", help="auto, cpu, cuda, cuda:k or mps (default: auto)")
    p.set_defaults(func=run)


def run(args) -> int:
    with distributed.session():  # under torchrun the ranks share the views; rank 0 reports
        return eval_run(args)


def eval_run(args) -> int:
    console = Console(stderr=True)
    check_range("--every", args.every, 1)
    check_out(args.out)
    sections = _ints(args.sections) if args.sections else None  # before any run is opened
    device = pick_device(args.device or "auto")
    out = (
        Path(args.out)
        if args.out
        else (Path(args.runs[0]) / "eval" if len(args.runs) == 1 else Path("eval"))
    )
    tools = scoring_tools(args.lpips, device)
    views, points, protocol, reports = [], [], None, {}
    opened = [open_run(f, device, v) for f, v in zip(args.runs, variants(args.runs), strict=True)]
    image_folders = image_names(opened) if args.save_images else {}
    check_writable(out, opened, image_folders, args.save_images)
    # views × settings; under torchrun this rank's share (each rank scores what it renders)
    total = sum(
        len(r.settings(sections, args.speed))
        * len(distributed.shard(split_views(r.source, args.split, args.every)))
        for r in opened
    )
    check_space(opened, sections, args)
    with Progress("eval", total, "views", console, enabled=distributed.is_main()) as bar:
        for folder, r in zip(args.runs, opened, strict=True):
            if args.consistency and (report := run_consistency(r, args.split, args.every, device)):
                reports[folder] = report
                bar.print(
                    f"{folder}: N={r.sections}: {100 * report['negative_fraction']:.1f} % "
                    "sections with ΔΦσ < 0, grad-mode vs integral render "
                    f"{report['grad_integral_psnr']:.2f} dB"
                )
            images = out / "images" / image_folders[r.folder] if args.save_images else None
            for e in r.evaluate(
                args.split, sections, args.speed, args.every, tools,
                not (args.no_reuse or args.speed),
                args.save_float, images, bar,
            ):  # fmt: skip
                # Tables: each run as trained (its N, its sampler); a single run's other N too.
                if e.as_trained or (len(args.runs) == 1 and e.n_sections != r.sections):
                    views += e.views
                points.append(e.speed)
                setting = (
                    r.spec.label
                    if e.n_sections is None
                    else f"N={e.n_sections} sampler {'on' if e.sampler else 'off'}"
                )
                bar.print(
                    f"{folder}: {setting}: PSNR "
                    f"{e.speed.psnr:.2f} dB, {e.speed.ms_per_frame:.1f} ms/frame, "
                    f"{e.speed.evals_per_ray:g} evaluations/ray"
                )
            if not distributed.is_main():
                continue  # ranks > 0 only render their share of the views
            protocol = protocol or protocol_for(
                r.source.scene, args.split, len(e.result.views), tools.lpips_text
            )
    if not distributed.is_main():
        return 0
    protocol = dataclasses.replace(protocol, stamps=stamps(device))
    scenes = aggregate(views, tools.notes())
    dataset = protocol.dataset.lower() if protocol.dataset in ("Blender", "LLFF") else None
    tables = scene_tables(scenes, compare_paper=args.compare == "paper", dataset=dataset)
    write_metrics_json(
        out / "metrics.json", views=views, scenes=scenes, protocol=protocol.as_dict()
    )
    write_csv(out / "views.csv", views)
    write_csv(out / "scenes.csv", scenes)
    markdown = to_markdown(tables, protocol)
    write_text(out / "tables.md", markdown)
    if reports:
        write_json(out / "consistency.json", reports)
    write_text(out / "tables.tex", to_latex(tables, protocol))
    print_rich(tables, protocol, Console())
    if args.speed:
        write_speed(out, points, protocol, device, _matmul_shape(r), r.spec.label)
    console.print(
        f"wrote {out}/tables.md, tables.tex, metrics.json, views.csv, scenes.csv"
        + (", speed.csv, speed.md, speed.png" if args.speed else "")
        + (f"; per-view images in {out}/images/" if args.save_images else "")
    )
    return 0


def image_names(runs) -> dict[Path, str]:
    """Run folder → its folder under OUT/images: the folder's name, made unique (two runs
    named ``run`` in different places get ``a-run`` and ``b-run``, their parents' names, else
    a number) so that no run's images overwrite another's."""
    names = {r.folder: r.folder.resolve().name for r in runs}
    taken = [n for n in names.values()]
    for folder, name in names.items():
        if taken.count(name) > 1:
            names[folder] = f"{folder.resolve().parent.name}-{name}"
    for i, (folder, name) in enumerate(names.items()):
        if list(names.values()).count(name) > 1:
            names[folder] = f"{name}-{i + 1}"
    return names


def check_writable(out: Path, runs, image_folders: dict[Path, str], save_images: bool) -> None:
    """Before anything renders: OUT, each run's ``renders/`` (where a render is kept for
    reuse) and, with --save-images, each ``OUT/images/<run>`` must be folders this process
    can create or write (no file, dangling link or loop in the way)."""
    preflight.check_out(out, "--out")
    for r in runs:
        preflight.check_out(r.folder / "renders", "")
        if save_images:
            preflight.check_out(out / "images" / image_folders[r.folder], "--save-images")


def check_space(runs, sections, args) -> None:
    """With --save-float, refuse a disk without room for the float colours (12 bytes a pixel,
    per view and setting, exactly what the ``.npy`` files take) before anything renders.
    The PNGs compress by an amount not known before: a disk that fills while they are written
    stops with one line, the files already written whole."""
    if not args.save_float:
        return
    for r in runs:
        scene = r.source.scene
        views = len(split_views(r.source, args.split, args.every))
        pixels = views * len(r.settings(sections, args.speed)) * scene.height * scene.width
        preflight.check_free_space(r.folder / "renders", 12 * pixels, "the float colours")


def _matmul_shape(r) -> tuple[int, int, int] | None:
    """One hidden layer of the run's model on one render chunk (None: its spec names no
    hidden width, `ModelSpec.flop_width`)."""
    if r.spec.flop_width is None:
        return None
    width = r.spec.flop_width(r.spec.settings(r.cfg))
    return r.cfg.render.chunk, width, width


def write_speed(
    out: Path, points, protocol, device, shape: tuple[int, int, int] | None, label: str
) -> None:
    text = speed_markdown(points, protocol.summary())
    # How close rendering gets to the machine: achieved GFLOP/s of the fastest point of the
    # (last) run's model against a plain matmul of its hidden-layer shape on the same device.
    auto = [p for p in points if p.method.startswith(label)] if shape else []
    if auto:
        best = min(auto, key=lambda p: p.ms_per_frame)
        pixels = int(protocol.resolution.split("×")[0]) * int(protocol.resolution.split("×")[1])
        achieved = best.flops_per_ray * pixels / (best.ms_per_frame / 1e3) / 1e9
        m, k, n = shape  # one hidden layer on one render chunk
        ref = matmul_gflops(m, k, n, device)
        text += (
            f"\nIntegral rendering at {best.label}: {achieved:.1f} GFLOP/s achieved "
            f"(matmul FLOPs only) vs {ref.gflops:.1f} GFLOP/s for a plain "
            f"[{m}×{k}]·[{k}×{n}] {ref.dtype} matmul on {ref.device} "
            f"({100 * achieved / ref.gflops:.0f} %).\n"
        )
    write_text(out / "speed.md", f"{text}\n{stamp_sentence(protocol.stamps)}\n")
    write_speed_csv(out / "speed.csv", points)
    plot_speed(
        points, out / "speed.png", title="PSNR against time per frame", protocol=protocol.summary()
    )
    Console().print(text)
