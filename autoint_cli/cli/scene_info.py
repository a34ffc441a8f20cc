"""``autoint scene-info``: load a dataset folder and summarise it (or say what is wrong)."""

from __future__ import annotations

import time

import numpy as np
from rich.console import Console
from rich.table import Table

from ..data import load_scene


def register(sub) -> None:
    from ..data import format_names

    p = sub.add_parser(
        "scene-info",
        help="load a scene folder (Blender, LLFF, transforms.json, DeepVoxels) and print what "
        "was found",
        description="Load a scene folder as autoint train would and print a summary (views, "
        "splits, focal length, near/far, NDC, background, render path), or the one-line "
        "problem that keeps it from loading.",
    )
    p.add_argument("path", metavar="PATH", help="scene folder, or builtin / builtin:<format>")
    p.add_argument(
        "--format",
        default="auto",
        choices=["auto", *format_names()],
        help="scene format (auto: detected from the files)",
    )
    p.add_argument("--factor", type=int, default=None, help="downscale (default 1; LLFF 8)")
    p.add_argument(
        "--background",
        default=None,
        choices=["white", "black", "none"],
        help="composite RGBA images on this (default: white; none keeps alpha)",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    start = time.perf_counter()
    scene = load_scene(args.path, args.format, factor=args.factor, background=args.background)
    seconds = time.perf_counter() - start
    k = scene.intrinsics[0]
    table = Table(title=f"{scene.source} ({scene.format})", show_header=False)
    rows = [
        ("images", f"{len(scene)} × {scene.height}×{scene.width}×{scene.images.shape[-1]}"),
        ("splits", ", ".join(f"{s} {len(i)}" for s, i in scene.splits.items())),
        ("focal (px)", f"{k.focal_x:.4f} × {k.focal_y:.4f}, centre ({k.cx:g}, {k.cy:g})"),
        ("near / far", f"{np.min(scene.near):.4g} / {np.max(scene.far):.4g}"),
        ("NDC", "yes" if scene.ndc else "no"),
        ("background", scene.background),
        ("render path", f"{0 if scene.render_poses is None else len(scene.render_poses)} poses"),
        ("loaded in", f"{seconds:.2f} s"),
    ]
    for name, value in rows:
        table.add_row(name, value)
    Console().print(table)
    return 0
